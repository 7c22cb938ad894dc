"""The vision pipeline on real photographs, and its refusals of images it cannot use.

Real photographs: every labels.json in ../shared/data/real, all by the Donald Danforth Plant Science Center (PlantCV's
Arabidopsis tray and ROI tutorial, CC BY 4.0; its workshop image, MIT; two growth-chamber images, MPL-2.0); each
folder's SOURCE.md or licence file has the attribution (docs/vision.md lists them).
"""

from __future__ import annotations

import json
import re
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest
from vision_rig import REAL, ROSETTE_STANDARD, labelled_class, needs_photos, photo_trays, real_spec, synthetic_tray

from classifier.errors import ImageError, MethodUnavailable, RoiError
from classifier.images import decode_image, read_image
from classifier.overlay import bubble_chart, draw_overlay
from classifier.pipeline import analyse_tray
from core.config import ClassifierConfig
from core.errors import UserError
from core.tray import parse_tray_spec
from core.typedconfig import build


@pytest.fixture(scope="module")
def photo_cache():
    return {}


def load_photo(cache: dict, path: Path) -> np.ndarray:
    if path not in cache:
        cache[path] = read_image(path)
    return cache[path]


@needs_photos
@pytest.mark.parametrize("path, tray", list(photo_trays()))
def test_real_photos_every_clear_cell_right(path, tray, photo_cache):
    analysis = analyse_tray(load_photo(photo_cache, path), real_spec(tray), roi=tray.get("roi") or "auto", config=ROSETTE_STANDARD)
    assert len(analysis.cells) == tray["rows"] * tray["cols"]
    wrong = []
    for label in tray.get("cells", []):
        if label.get("borderline"):
            continue
        cell = analysis.cell(label["row"], label["col"])
        if cell.cls != labelled_class(label):
            wrong.append(f"({label['row']},{label['col']}) {label['class']} read as {cell.cls}, {cell.features['leaf_fraction']:.4f} of the cell")
    assert not wrong, wrong


@needs_photos
@pytest.mark.parametrize("path, tray", [p for p in photo_trays() if any("leaf_area_px" in c for c in p.values[1].get("cells", []))])
def test_real_photos_boxes_hold_the_whole_rosette(path, tray, photo_cache):
    """PlantCV's own per-plant leaf areas (px) are matched within 15 % (another segmentation):
    the refined box takes in the whole plant and none of a neighbour's."""
    reference = [c for c in tray["cells"] if c.get("leaf_area_px", 0) >= 5000]
    analysis = analyse_tray(load_photo(photo_cache, path), real_spec(tray), roi=tray.get("roi") or "auto", config=ROSETTE_STANDARD)
    for label in reference:
        measured = analysis.cell(label["row"], label["col"]).features["leaf_area_px"]
        assert measured == pytest.approx(label["leaf_area_px"], rel=0.15), (label["row"], label["col"])


@needs_photos
def test_real_photo_empty_cell_is_found_despite_algae(photo_cache):
    labels = json.loads((REAL / "plantcv-arabidopsis-tray" / "labels.json").read_text())
    strip = labels["trays"][0]
    analysis = analyse_tray(load_photo(photo_cache, REAL / "plantcv-arabidopsis-tray" / labels["image"]), real_spec(strip),
                            roi=strip["roi"], config=ROSETTE_STANDARD)
    empty = [c for c in analysis.cells if c.cls == "empty"]
    assert [(c.row, c.col) for c in empty] == [(1, 4)]
    assert empty[0].confidence > 0.9 and empty[0].features["leaf_area_px"] == 0
    # the weak seedling at (1,1) sits among algae: it is found, and the green substrate is measured as moss
    assert analysis.cell(1, 1).cls == "weak"
    assert max(c.features["moss_fraction"] for c in analysis.cells) > 0.02


@needs_photos
def test_grid_refinement_moves_boxes_onto_the_cells(photo_cache):
    """A region 4 % of a pitch off to the left: the refined boxes land where the exact region puts them."""
    labels = json.loads((REAL / "plantcv-arabidopsis-tray" / "labels.json").read_text())
    tray = labels["trays"][1]
    image = load_photo(photo_cache, REAL / "plantcv-arabidopsis-tray" / labels["image"])
    spec = real_spec(tray)
    x0, y0, x1, y1 = tray["roi"]
    pitch_px = (x1 - x0) / tray["cols"]
    good = analyse_tray(image, spec, roi=tray["roi"], config=ROSETTE_STANDARD)
    off = round(0.04 * pitch_px * 2.5)
    moved = analyse_tray(image, spec, roi=[x0 - off, y0, x1 - off, y1], config=ROSETTE_STANDARD)
    nominal = analyse_tray(image, spec, roi=[x0 - off, y0, x1 - off, y1], config=build(
        ClassifierConfig, {"weak_area_fraction": 0.0005, "healthy_area_fraction": 0.035, "grid_refine_pitch": 0.0}))
    good_centres = np.array([c.centre_px for c in good.cells])
    moved_err = np.abs(np.array([c.centre_px for c in moved.cells]) - good_centres).max()
    nominal_err = np.abs(np.array([c.centre_px for c in nominal.cells]) - good_centres).max()
    assert nominal_err > 0.8 * off
    assert moved_err < 0.03 * pitch_px


def test_threshold_standard_in_mm2_and_confidence():
    spec = parse_tray_spec("21")
    px_per_mm = 2.0
    plants = {0: 0.0, 1: 0.01, 2: 0.02, 3: 0.30, 4: 0.04}
    image = synthetic_tray(spec, px_per_mm, plants)
    analysis = analyse_tray(image, spec, roi="full")
    assert analysis.mm_per_px == pytest.approx(0.5)
    # default standard: 0.1 % and 3.5 % of the opening
    assert [analysis.cells[i].cls for i in range(5)] == ["empty", "weak", "weak", "healthy", "healthy"]
    opening_mm2 = spec.cell_top_x_mm * spec.cell_top_y_mm
    assert analysis.cells[3].features["leaf_area_mm2"] == pytest.approx(0.30 * opening_mm2, rel=0.05)
    assert analysis.cells[3].confidence > analysis.cells[4].confidence  # 0.04 is close to the 0.035 standard
    assert analysis.cells[0].probabilities["empty"] > 0.99
    assert sum(analysis.cells[2].probabilities.values()) == pytest.approx(1.0)
    # the operator's standard in mm^2 overrides the fractions
    strict = build(ClassifierConfig, {"weak_area_mm2": 0.015 * opening_mm2, "healthy_area_mm2": 0.4 * opening_mm2})
    again = analyse_tray(image, spec, roi="full", config=strict)
    assert [again.cells[i].cls for i in range(5)] == ["empty", "empty", "weak", "weak", "weak"]
    assert again.standard_mm2 == pytest.approx((0.015 * opening_mm2, 0.4 * opening_mm2))


def test_json_has_the_documented_shape():
    spec = parse_tray_spec("32")
    analysis = analyse_tray(synthetic_tray(spec, 1.5, {5: 0.3}), spec, roi="full")
    data = json.loads(json.dumps(analysis.to_dict()))
    assert data["tray"]["rows"] == 4 and data["tray"]["cols"] == 8 and len(data["tray"]["roi"]) == 4
    assert [(c["row"], c["col"]) for c in data["cells"]][:3] == [(1, 1), (1, 2), (1, 3)]
    cell = data["cells"][5]
    assert {"row", "col", "class", "confidence", "leaf_area_px", "leaf_area_mm2"} <= set(cell)
    assert cell["class"] == "healthy" and cell["leaf_area_px"] > 0
    assert {"region", "warp", "split", "features", "classes", "total"} <= set(data["timing_ms"])


def test_overlay_and_bubble_chart_use_the_paper_colours():
    spec = parse_tray_spec("21")
    analysis = analyse_tray(synthetic_tray(spec, 2.0, {0: 0.3, 1: 0.01}), spec, roi="full")
    overlay = draw_overlay(analysis)
    assert overlay.shape == analysis.rectified.shape
    x0, y0, x1, _ = analysis.cells[0].box_px
    top_edge = overlay[y0, x0 + 5 : x1 - 5].astype(int)
    assert (top_edge[:, 1] > top_edge[:, 2] + 60).mean() > 0.8  # healthy: green box
    x0, y0, x1, _ = analysis.cells[1].box_px
    top_edge = overlay[y0, x0 + 5 : x1 - 5].astype(int)
    assert (top_edge[:, 2] > top_edge[:, 1] + 60).mean() > 0.8  # weak: red box
    chart = bubble_chart(analysis)
    assert chart.shape[2] == 3 and chart.shape[1] > chart.shape[0]
    on_source = draw_overlay(analysis, source_bgr=analysis.rectified)
    assert on_source.shape == analysis.rectified.shape


def test_cnn_without_checkpoint_is_a_clear_refusal(tmp_path):
    spec = parse_tray_spec("21")
    config = build(ClassifierConfig, {"model_path": str(tmp_path / "none.pt")})
    with pytest.raises(MethodUnavailable, match="cnn method not available"):
        analyse_tray(synthetic_tray(spec, 2.0, {}), spec, roi="full", method="cnn", config=config)


def test_cnn_is_called_with_the_cell_images():
    class Recorder:
        input_size = 64
        class_names = ("empty", "weak", "healthy")

        def __init__(self):
            self.calls = []

        def predict(self, cells):
            self.calls.append([c.shape for c in cells])
            return [("healthy", {"empty": 0.1, "weak": 0.2, "healthy": 0.7}) for _ in cells]

    spec = parse_tray_spec("21")
    recorder = Recorder()
    analysis = analyse_tray(synthetic_tray(spec, 2.0, {}), spec, roi="full", method="cnn", cnn=recorder)
    assert len(recorder.calls) == 1 and len(recorder.calls[0]) == 21
    assert analysis.method == "cnn" and analysis.classes() == ["healthy"] * 21
    # the cells are bare substrate: the evidence rule keeps the cnn's class but doubts it ...
    assert analysis.cells[0].confidence == 0.5 and "no leaf" in analysis.cells[0].doubt and analysis.review.needed
    # ... and, turned off, leaves the cnn's verdict as it was
    plain = analyse_tray(synthetic_tray(spec, 2.0, {}), spec, roi="full", method="cnn", cnn=recorder,
                         config=build(ClassifierConfig, {"evidence_rule": False}))
    assert plain.classes() == ["healthy"] * 21 and plain.cells[0].confidence == 0.7 and not plain.cells[0].doubt


def jpeg_bytes(image: np.ndarray) -> bytes:
    return cv2.imencode(".jpg", image)[1].tobytes()


def test_bad_images_are_refused_by_name(tmp_path):
    good = jpeg_bytes(synthetic_tray(parse_tray_spec("21"), 1.0, {}))
    cases = {
        "empty.jpg": (b"", "empty file (0 bytes)"),
        "cut.jpg": (good[: len(good) // 2], "truncated JPEG"),
        "cut.png": (cv2.imencode(".png", np.zeros((50, 50, 3), np.uint8))[1].tobytes()[:-30], "truncated PNG"),
        "garbage.jpg": (bytes(range(256)) * 40, "not a readable image"),
        "IMG_0001.HEIC": (b"\x00\x00\x00\x18ftypheic\x00\x00\x00\x00mif1heic" + bytes(2000), "a HEIF/AVIF picture"),
        "tiny.png": (cv2.imencode(".png", np.zeros((10, 12, 3), np.uint8))[1].tobytes(), "12x10 px, too small"),
    }
    for name, (data, message) in cases.items():
        path = tmp_path / name
        path.write_bytes(data)
        with pytest.raises(ImageError, match=re.escape(message)) as caught:
            read_image(path)
        assert str(path) in str(caught.value)
    with pytest.raises(ImageError, match="no such file"):
        read_image(tmp_path / "absent.jpg")
    with pytest.raises(ImageError, match="is a folder"):
        read_image(tmp_path)
    assert decode_image(good, "good.jpg").shape[2] == 3


def with_exif_thumbnail(encoded: bytes, thumbnail: bytes) -> bytes:
    """The JPEG with an APP1 segment right after its SOI that holds a whole small JPEG (as a camera's Exif thumbnail)."""
    payload = b"Exif\x00\x00" + thumbnail
    return encoded[:2] + b"\xff\xe1" + struct.pack(">H", len(payload) + 2) + payload + encoded[2:]


@pytest.mark.parametrize("progressive", [False, True])
def test_a_phone_photo_with_data_after_its_end_is_read_and_a_cut_one_still_refused(progressive):
    """A motion photo carries an MP4 after the JPEG's end, so the end-of-image marker is not at the file's end. The
    picture is read as it is, and a photograph cut short is still refused, though an Exif thumbnail inside it holds an
    end-of-image marker of its own."""
    image = synthetic_tray(parse_tray_spec("21"), 1.0, {})
    flags = [cv2.IMWRITE_JPEG_PROGRESSIVE, int(progressive), cv2.IMWRITE_JPEG_RST_INTERVAL, 2 * int(progressive)]
    encoded = cv2.imencode(".jpg", image, flags)[1].tobytes()
    expected = cv2.imdecode(np.frombuffer(encoded, np.uint8), cv2.IMREAD_COLOR)
    video = b"\x00\x00\x00\x18ftypmp42" + bytes(np.random.default_rng(1).integers(0, 255, 50_000, dtype=np.uint8))
    assert np.array_equal(decode_image(encoded + video, "motion.jpg"), expected)
    framed = with_exif_thumbnail(encoded, jpeg_bytes(cv2.resize(image, (32, 24))))
    assert np.array_equal(decode_image(framed + video, "motion.jpg"), expected)
    for cut in (len(framed) // 2, len(framed) - 1):
        with pytest.raises(ImageError, match="cut.jpg: truncated JPEG"):
            decode_image(framed[:cut], "cut.jpg")
    png = cv2.imencode(".png", image)[1].tobytes()
    assert np.array_equal(decode_image(png + video, "trailer.png"), image)
    with pytest.raises(ImageError, match="truncated PNG"):
        decode_image(png[: len(png) // 2] + video[:100], "cut.png")


@pytest.mark.parametrize(("bits", "suffix"), [(10, ".png"), (12, ".png"), (12, ".tiff"), (14, ".tiff"), (16, ".png")])
def test_a_machine_vision_cameras_16_bit_file_reads_at_the_depth_its_values_use(bits, suffix):
    """12-bit data in a 16-bit file, read as 16 bits, is a nearly black picture (values 0..15) that still has colour."""
    image = synthetic_tray(parse_tray_spec("21"), 1.0, {})
    wide = (image.astype(np.uint16) << (bits - 8)) | (image.astype(np.uint16) >> (16 - bits))  # the camera's full range
    decoded = decode_image(cv2.imencode(suffix, wide)[1].tobytes(), f"camera{suffix}")
    assert decoded.dtype == np.uint8 and np.abs(decoded.astype(int) - image).max() <= 1


def jpeg_with_orientation(image: np.ndarray, orientation: int) -> bytes:
    """A JPEG whose Exif block holds only the Orientation tag (as a phone writes one held sideways)."""
    encoded = jpeg_bytes(image)
    entry = struct.pack("<HHIHH", 0x0112, 3, 1, orientation, 0)  # Orientation, SHORT, one value
    tiff = b"II*\x00" + struct.pack("<I", 8) + struct.pack("<H", 1) + entry + struct.pack("<I", 0)
    app1 = b"Exif\x00\x00" + tiff
    return encoded[:2] + b"\xff\xe1" + struct.pack(">H", len(app1) + 2) + app1 + encoded[2:]


def test_a_photograph_reads_the_same_in_every_file_format_a_camera_or_tool_writes(tmp_path):
    """16-bit and alpha PNGs, WebP, BMP, TIFF and a phone's sideways JPEG (Exif orientation 6: stored turned a
    quarter anticlockwise, shown upright) decode to the same upright 8-bit picture, so the classes do not change."""
    spec = parse_tray_spec("21")
    plants = {0: 0.3, 1: 0.01, 4: 0.2, 8: 0.02, 13: 0.25}
    image = synthetic_tray(spec, 3.0, plants)
    files = {
        "tray.png": cv2.imencode(".png", image)[1].tobytes(),
        "tray16.png": cv2.imencode(".png", image.astype(np.uint16) * 257)[1].tobytes(),
        "alpha.png": cv2.imencode(".png", cv2.cvtColor(image, cv2.COLOR_BGR2BGRA))[1].tobytes(),
        "tray.webp": cv2.imencode(".webp", image, [cv2.IMWRITE_WEBP_QUALITY, 101])[1].tobytes(),  # > 100: lossless
        "tray.bmp": cv2.imencode(".bmp", image)[1].tobytes(),
        "tray.tif": cv2.imencode(".tif", image)[1].tobytes(),
    }
    files["phone.jpg"] = jpeg_with_orientation(cv2.rotate(image, cv2.ROTATE_90_COUNTERCLOCKWISE), 6)
    decoded = {}
    for name, data in files.items():
        (tmp_path / name).write_bytes(data)
        decoded[name] = read_image(tmp_path / name)
        assert decoded[name].dtype == np.uint8 and decoded[name].shape == image.shape, name
        if name != "phone.jpg":  # lossless
            assert np.array_equal(decoded[name], image), name
    assert np.abs(decoded["phone.jpg"].astype(int) - decode_image(jpeg_bytes(image), "upright.jpg").astype(int)).mean() < 2.0
    # the default standard: weak from 0.1 % of the opening, healthy from 3.5 %
    expected = ["healthy" if plants.get(i, 0) >= 0.04 else "weak" if plants.get(i) else "empty" for i in range(spec.rows * spec.cols)]
    for name, picture in decoded.items():
        assert analyse_tray(picture, spec, roi="full").classes() == expected, name


def test_images_that_show_no_tray_are_refused():
    spec = parse_tray_spec("50")
    noise = np.random.default_rng(3).integers(0, 256, (600, 1100, 3), dtype=np.uint8)
    for roi in ("full", "auto"):
        with pytest.raises(RoiError, match="noise.png"):
            analyse_tray(noise, spec, roi=roi, source="noise.png")
    flat = np.full((600, 1100, 3), (60, 80, 100), dtype=np.uint8)
    with pytest.raises(RoiError):
        analyse_tray(flat, spec, roi="full", source="flat.png")
    with pytest.raises(ImageError, match="cells would be .* px across"):
        analyse_tray(np.full((60, 100, 3), (40, 60, 90), np.uint8), parse_tray_spec("200"), roi="full", source="small.png")
    with pytest.raises(ImageError, match="black.png: the picture has no colour"):  # nor a black one
        analyse_tray(np.zeros((600, 1100, 3), np.uint8), spec, roi="full", source="black.png")


@needs_photos
def test_a_photo_without_a_tray_is_refused(photo_cache):
    """Inside one real cell: substrate, perlite and a rosette, but no walls."""
    image = load_photo(photo_cache, REAL / "plantcv-arabidopsis-tray" / "arabidopsis_tray.jpg")[1000:1400, 250:1050]
    with pytest.raises(RoiError, match="no 5x10 tray grid"):
        analyse_tray(np.ascontiguousarray(image), parse_tray_spec("50"), roi="full", source="soil.jpg")


@pytest.mark.parametrize(
    "roi, message",
    [
        ("1,2,3", "expected auto, full, 4 numbers"),
        ("10,10,5,20", "needs x1 > x0"),
        ("0,0,100,0,100,100,0,100".replace("100,100,0,100", "0,100,100,100"), "convex"),
        ("0,0,0,100,100,100,100,0", "anticlockwise"),
        ("left", "expected auto, full"),
    ],
)
def test_bad_roi_text_is_refused(roi, message):
    spec = parse_tray_spec("21")
    with pytest.raises(RoiError, match=message):
        analyse_tray(synthetic_tray(spec, 1.0, {}), spec, roi=roi)


def test_errors_are_user_errors():
    for error in (ImageError, RoiError, MethodUnavailable):
        assert issubclass(error, UserError)


@pytest.fixture(scope="module")
def bad_files(tmp_path_factory):
    folder = tmp_path_factory.mktemp("bad")
    good = jpeg_bytes(synthetic_tray(parse_tray_spec("21"), 1.0, {}))
    (folder / "empty.jpg").write_bytes(b"")
    (folder / "cut.jpg").write_bytes(good[: len(good) // 3])
    (folder / "garbage.png").write_bytes(b"\x89PNG\r\n\x1a\n" + bytes(range(256)) * 8 + b"IEND\xaeB`\x82")
    cv2.imwrite(str(folder / "tiny.png"), np.zeros((8, 8, 3), np.uint8))
    cv2.imwrite(str(folder / "noise.png"), np.random.default_rng(5).integers(0, 256, (500, 900, 3), dtype=np.uint8))
    return folder


@pytest.mark.parametrize(
    "name, extra, message",
    [
        ("missing.jpg", [], "missing.jpg: no such file or folder"),
        ("empty.jpg", [], "empty.jpg: empty file (0 bytes)"),
        ("cut.jpg", [], "cut.jpg: truncated JPEG"),
        ("garbage.png", [], "garbage.png: not a readable image"),
        ("tiny.png", [], "tiny.png: image is 8x8 px, too small"),
        ("noise.png", [], "noise.png: no 5x10 tray found"),
        ("noise.png", ["--roi", "full"], "noise.png: no 5x10 tray grid"),
        ("noise.png", ["--roi", "1,2,3"], "roi '1,2,3': expected auto, full"),
        ("noise.png", ["--method", "cnn", "--config", "MISSING_MODEL"], "cnn method not available"),
        ("noise.png", ["--overlay", "/no/such/dir/out.png", "--roi", "0,0,900,500", "--tray", "2x2"], ""),
    ],
)
def test_classify_command_refuses_in_one_line(cli, bad_files, tmp_path, name, extra, message):
    extra = list(extra)
    if "MISSING_MODEL" in extra:
        config = tmp_path / "machine.toml"
        config.write_text(f'[classifier]\nmodel_path = "{tmp_path / "none.pt"}"\n')
        extra[extra.index("MISSING_MODEL")] = str(config)
    result = cli("classify", str(bad_files / name), "--tray", "50", *extra)
    assert result.returncode == 2, result.stderr
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in result.stderr and result.stdout == ""
    assert lines[0].startswith("cullreplant classify: ") and message in lines[0]


@needs_photos
def test_classify_command_on_a_real_photo(cli, tmp_path):
    labels = json.loads((REAL / "plantcv-arabidopsis-tray" / "labels.json").read_text())
    tray = labels["trays"][1]
    x0, y0, x1, y1 = tray["roi"]
    spec = real_spec(tray)
    config = tmp_path / "machine.toml"
    config.write_text('[classifier]\nmethod = "threshold"\nweak_area_fraction = 0.0005\nhealthy_area_fraction = 0.035\n')
    overlay, bubbles = tmp_path / "overlay.png", tmp_path / "bubbles.png"
    result = cli(
        "classify", str(REAL / "plantcv-arabidopsis-tray" / labels["image"]), "--tray", "3x5",
        "--tray-mm", f"{spec.outer_x_mm}x{spec.outer_y_mm}", "--rim-mm", "0", "--roi", f"{x0},{y0},{x1},{y1}",
        "--config", str(config), "--json", "--overlay", str(overlay), "--bubbles", str(bubbles),
    )
    assert result.returncode == 0, result.stderr
    data = json.loads(result.stdout)
    assert (data["tray"]["rows"], data["tray"]["cols"]) == (3, 5)
    classes = {(c["row"], c["col"]): c["class"] for c in data["cells"]}
    for label in tray["cells"]:
        if not label.get("borderline"):
            assert classes[label["row"], label["col"]] == label["class"]
    assert cv2.imread(str(overlay)).shape[:2] == (round(spec.outer_y_mm / data["tray"]["mm_per_px"]), x1 - x0)
    assert cv2.imread(str(bubbles)) is not None
