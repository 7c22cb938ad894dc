"""Image-folder data sets: labels from folders, split by whole trays, a hash that names the exact data."""

import pytest
from cnn_synth import write_folder

from classifier.cnn.data import DatasetError, dataset_hash, load_images, scan_image_folder, split_by_tray, tray_id_of


def test_labels_come_from_the_class_folders(tmp_path):
    samples = scan_image_folder(write_folder(tmp_path, trays=2, cells_per_tray=6))
    assert len(samples) == 12
    assert {(s.path.parent.name, s.label) for s in samples} == {("empty", 0), ("weak", 1), ("healthy", 2)}
    images, labels = load_images(samples, 24)
    assert images.shape == (12, 3, 24, 24) and images.dtype.name == "uint8" and labels.tolist() == [s.label for s in samples]


def test_split_keeps_every_tray_on_one_side(tmp_path):
    samples = scan_image_folder(write_folder(tmp_path, trays=10, cells_per_tray=6))
    train, val = split_by_tray(samples, 0.3, seed=1)
    assert len(train) + len(val) == len(samples)
    assert not {s.tray_id for s in train} & {s.tray_id for s in val}
    assert len({s.tray_id for s in val}) == 3
    again, _ = split_by_tray(samples, 0.3, seed=1)
    other, _ = split_by_tray(samples, 0.3, seed=2)
    assert again == train and {s.tray_id for s in other} != {s.tray_id for s in train}


def test_tray_id_is_the_file_name_prefix(tmp_path):
    assert tray_id_of(tmp_path / "scene0042__r03c07.png") == "scene0042"
    assert tray_id_of(tmp_path / "IMG_1234.png") == "IMG_1234"


def test_hash_changes_with_any_byte_or_label(tmp_path):
    root = write_folder(tmp_path, trays=2, cells_per_tray=3)
    before = dataset_hash(scan_image_folder(root), root)
    assert before == dataset_hash(scan_image_folder(root), root)
    victim = next((root / "weak").iterdir())
    data = bytearray(victim.read_bytes())
    data[-20] ^= 1
    victim.write_bytes(bytes(data))
    changed = dataset_hash(scan_image_folder(root), root)
    assert changed != before
    victim.rename(root / "healthy" / victim.name)
    assert dataset_hash(scan_image_folder(root), root) != changed


def test_unusable_folders_are_named(tmp_path):
    with pytest.raises(DatasetError, match="not a folder"):
        scan_image_folder(tmp_path / "missing")
    with pytest.raises(DatasetError, match="expected class folders"):
        scan_image_folder(tmp_path)
    (tmp_path / "weak").mkdir()
    with pytest.raises(DatasetError, match="hold no images"):
        scan_image_folder(tmp_path)
    (tmp_path / "weak" / "one__a.png").write_bytes(b"")
    with pytest.raises(DatasetError, match="all images belong to one tray"):
        split_by_tray(scan_image_folder(tmp_path), 0.2, 0)
    with pytest.raises(DatasetError, match="not a readable image"):
        load_images(scan_image_folder(tmp_path), 16)


def test_a_built_set_is_found_by_its_split_folders(tmp_path):
    from classifier.cnn.data import split_roots

    assert split_roots(write_folder(tmp_path / "plain", trays=1, cells_per_tray=3)) is None
    write_folder(tmp_path / "built" / "test", trays=1, cells_per_tray=3)
    assert split_roots(tmp_path / "built") == {"test": tmp_path / "built" / "test"}
