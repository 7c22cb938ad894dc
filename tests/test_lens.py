"""The lens correction (classifier/lens.py, `camera.lens`, `cullreplant camera calibrate`): chessboard photographs taken
through a barrel lens (bench_lens' model, RENDERED) calibrate it, and the corrected frames have straight walls again."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from bench.bench_lens import BOARD_CORNERS, chessboard_views, distorted, distorted_box, distorted_points
from classifier.errors import ImageError
from classifier.lens import CalibrationError, Undistorter, calibrate, undistorter
from classifier.sources import open_source
from core.config import LensConfig, MachineConfig
from core.typedconfig import ConfigError, build
from host.camera import CameraLink

WIDTH, HEIGHT = 960, 720


def bend_from_straight_px(points_px: np.ndarray, scene_px: np.ndarray) -> float:
    """How far points lie from the best plane projection of the scene points they show (0: straight lines stay straight)."""
    homography, _ = cv2.findHomography(scene_px, points_px, 0)
    projected = cv2.perspectiveTransform(scene_px.reshape(-1, 1, 2), homography).reshape(-1, 2)
    return float(np.abs(points_px - projected).max())


@pytest.fixture(scope="module")
def barrel_calibration():
    views = {f"board{i}.png": distorted(view, 0.2) for i, view in enumerate(chessboard_views(WIDTH, HEIGHT))}
    return calibrate(views, BOARD_CORNERS, 25.0)


def test_chessboards_through_a_barrel_lens_calibrate_it_and_the_correction_straightens_the_scene(barrel_calibration):
    lens = barrel_calibration.lens
    assert (lens.width_px, lens.height_px) == (WIDTH, HEIGHT) and len(barrel_calibration.used) == 10
    assert barrel_calibration.rms_px < 0.3 and lens.k1 < -0.2  # barrel
    xs, ys = np.meshgrid(np.linspace(60, WIDTH - 60, 12), np.linspace(50, HEIGHT - 50, 9))
    scene = np.column_stack([xs.ravel(), ys.ravel()])
    seen = distorted_points(scene, (HEIGHT, WIDTH), 0.2)
    corrected = Undistorter(lens).points(seen, WIDTH, HEIGHT)
    assert bend_from_straight_px(seen, scene) > 10 and bend_from_straight_px(corrected, scene) < 2.0


def test_the_correction_scales_to_a_frame_of_the_same_proportions_and_refuses_another(barrel_calibration):
    correct = Undistorter(barrel_calibration.lens)
    picture = distorted(chessboard_views(WIDTH, HEIGHT, count=1, seed=5)[0], 0.2)
    full = correct(picture)
    half = correct(cv2.resize(picture, (WIDTH // 2, HEIGHT // 2), interpolation=cv2.INTER_AREA))
    assert half.shape == (HEIGHT // 2, WIDTH // 2, 3)
    assert np.abs(cv2.resize(full, (WIDTH // 2, HEIGHT // 2), interpolation=cv2.INTER_AREA).astype(int) - half).mean() < 6
    with pytest.raises(ImageError, match=f"the frame is 960x540 px, but the lens calibration .* is for {WIDTH}x{HEIGHT}"):
        correct(np.zeros((540, 960, 3), np.uint8))


def test_a_calibration_is_refused_in_words_where_the_board_is_not_seen():
    views = {f"board{i}.png": view for i, view in enumerate(chessboard_views(WIDTH, HEIGHT, count=4))}
    with pytest.raises(CalibrationError, match=r"found in 0 of 4 pictures .* Check --board"):
        calibrate(views, (8, 6), 25.0)  # the wrong corner count
    blank = {"a.png": views["board0.png"], "b.png": views["board1.png"], "wall.png": np.full((HEIGHT, WIDTH, 3), 200, np.uint8)}
    with pytest.raises(CalibrationError, match=r"found in 2 of 3 pictures \(a.png, b.png\).* Not found in: wall.png"):
        calibrate(blank, BOARD_CORNERS, 25.0)
    with pytest.raises(CalibrationError, match="the pictures differ in size"):
        calibrate({"a.png": views["board0.png"], "b.png": views["board1.png"][:700]}, BOARD_CORNERS, 25.0)


def test_camera_lens_is_validated_when_the_configuration_loads():
    assert not MachineConfig().camera.lens.active and undistorter(MachineConfig().camera.lens) is None
    with pytest.raises(ConfigError, match="camera.lens: k1 given but width_px is 0"):
        build(MachineConfig, {"camera": {"lens": {"k1": -0.3}}})
    with pytest.raises(ConfigError, match="camera.lens: fx_px must be above 0"):
        build(MachineConfig, {"camera": {"lens": {"width_px": 640, "height_px": 480}}})
    with pytest.raises(ConfigError, match=r"camera.lens: the principal point \(700, 240\) lies outside the 640x480"):
        build(MachineConfig, {"camera": {"lens": {"width_px": 640, "height_px": 480, "fx_px": 500, "fy_px": 500,
                                                  "cx_px": 700, "cy_px": 240}}})


def test_the_hosts_camera_gives_corrected_frames_and_takes_a_new_lens_between_grabs(barrel_calibration, tmp_path):
    picture = distorted(chessboard_views(WIDTH, HEIGHT, count=1, seed=7)[0], 0.2)
    path = tmp_path / "frame.png"
    cv2.imwrite(str(path), picture)
    camera = CameraLink(str(path), lens=barrel_calibration.lens)
    try:
        corrected = camera.grab().image_bgr
        assert np.array_equal(corrected, Undistorter(barrel_calibration.lens)(picture))
        camera.retarget(str(path), LensConfig())  # the operator took the correction out
        assert np.array_equal(camera.grab().image_bgr, picture)
    finally:
        camera.close()
    wide = build(LensConfig, {"width_px": 640, "height_px": 360, "fx_px": 500, "fy_px": 500, "cx_px": 320, "cy_px": 180})
    source = open_source(str(path), correct=Undistorter(wide))  # 16:9, the frame 4:3
    try:
        with pytest.raises(ImageError, match=f"{path}: the frame is {WIDTH}x{HEIGHT} px, but the lens calibration"):
            source.read()
    finally:
        source.close()


@pytest.mark.slow
def test_calibrate_from_photographs_then_classify_a_tray_through_the_same_lens_as_square_on(cli, tmp_path):
    """A 200-cell tray photographed through a strong barrel lens (bench_lens strength 0.3, RENDERED): uncorrected its
    walls are found nowhere and the review holds it; with the table `camera calibrate` printed as the configuration its
    cells come out as the same tray's square-on."""
    from core.config import TrayConfig
    from scene import SceneParams, random_truth, render_tray

    spec = TrayConfig().tray_spec("200")
    scene = render_tray(spec, random_truth(spec, np.random.default_rng(8)), SceneParams(tray_px=1400, margin_frac=0.03), seed=8)
    height, width = scene.image.shape[:2]
    boards = tmp_path / "boards"
    boards.mkdir()
    for index, view in enumerate(chessboard_views(width, height)):
        cv2.imwrite(str(boards / f"board{index:02d}.png"), distorted(view, 0.3))
    cv2.imwrite(str(boards / "notes.txt.png"), np.full((height, width, 3), 90, np.uint8))  # a picture with no board
    made = cli("camera", "calibrate", str(boards), "--board", "9x6", "--out", str(tmp_path / "lens.toml"))
    assert made.returncode == 0, made.stderr
    assert "[camera.lens]" in made.stdout and "board not found in 1" in made.stderr
    assert "warning: no board corner was seen in the picture's top left" in made.stderr  # these 10 poses never went there
    assert (tmp_path / "lens.toml").read_text() == made.stdout
    photo = tmp_path / "tray.png"
    cv2.imwrite(str(photo), distorted(scene.image, 0.3))
    corners = np.asarray(scene.tray_corners_px)
    square_on = (*corners.min(axis=0), *corners.max(axis=0))
    answers = {}
    for name, box, extra in (("uncorrected", distorted_box(square_on, scene.image.shape, 0.3), ()),
                             ("corrected", square_on, ("--config", str(tmp_path / "lens.toml")))):
        run = cli("classify", str(photo), "--tray", "200", "--roi", ",".join(f"{v:.1f}" for v in box), "--json", *extra)
        assert run.returncode == 0, run.stderr
        answers[name] = json.loads(run.stdout)
    right = {name: sum(c["class"] == t.cls for c, t in zip(a["cells"], scene.truth, strict=True)) for name, a in answers.items()}
    assert answers["uncorrected"]["review"]["needed"] and right["uncorrected"] < 190, right
    assert answers["corrected"]["grid"]["mode"] == "fitted" and not answers["corrected"]["review"]["needed"]
    assert right["corrected"] >= 196, right


def test_camera_calibrate_refuses_in_one_line(cli, tmp_path):
    (tmp_path / "empty").mkdir()
    cases = [(("camera", "calibrate", str(tmp_path / "empty")), "no pictures in this folder"),
             (("camera", "calibrate", str(tmp_path / "absent.png")), "absent.png: no such file"),
             (("camera", "calibrate", str(tmp_path / "empty"), "--board", "9"), "--board '9': give the inner corners"),
             (("camera", "calibrate", str(tmp_path / "empty"), "--square-mm", "0"), "--square-mm 0: must be above 0")]
    for args, message in cases:
        run = cli(*args)
        assert run.returncode == 2 and message in run.stderr and "Traceback" not in run.stderr, (args, run.stderr)


def test_a_calibration_names_the_parts_of_the_picture_no_board_reached_and_a_picture_that_does_not_fit():
    everywhere = calibrate({f"board{i}.png": view for i, view in enumerate(chessboard_views(1280, 960))}, BOARD_CORNERS, 25.0)
    assert everywhere.unseen_zones == () and everywhere.warnings() == []
    assert len(everywhere.picture_rms_px) == 10 and max(everywhere.picture_rms_px) < 0.3
    middle = {f"board{i}.png": distorted(view, 0.2) for i, view in enumerate(chessboard_views(WIDTH, HEIGHT, reach=0.1))}
    near_middle = calibrate(middle, BOARD_CORNERS, 25.0)
    assert {"top left", "bottom right"} <= set(near_middle.unseen_zones) and "middle" not in near_middle.unseen_zones
    assert any("correction there is extrapolated" in w and "bottom right" in w for w in near_middle.warnings())
    rows, columns = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float32)
    middle["board3.png"] = cv2.remap(middle["board3.png"], columns + 4 * np.sin(rows / 40), rows, cv2.INTER_LINEAR)
    rippled = calibrate(middle, BOARD_CORNERS, 25.0)  # that board was not flat
    assert [w.split(":")[0] for w in rippled.warnings() if "reprojection error" in w] == ["board3.png"]
