"""Detector and Baseline: masks equal to the CLI's bit for bit, files shared with the CLI both
ways, the exported Rust, the program and its graph, and the baselines."""

import json
import re
from pathlib import Path

import evovis
import numpy as np


def test_detect_equals_the_cli_s_masks_bit_for_bit(scene, cli_detector, run_cli, tmp_path):
    run_cli("detect", scene / "test" / "images", "--detector", cli_detector, "--out", tmp_path)
    detector = evovis.load(cli_detector)
    data = evovis.Dataset(scene)
    masks = detector.detect(data.test.images)
    assert len(masks) == len(data.test.images) == 12
    folder = tmp_path / cli_detector.parent.name
    for name, mask in zip(data.test.names, masks):
        from_cli = evovis.read_mask(folder / name)
        assert mask.dtype == np.uint8 and mask.shape == from_cli.shape == (72, 96)
        assert np.array_equal(mask, from_cli), name
        assert set(np.unique(mask)) <= {0, 255}
    # One image, a stacked batch, and RGB input give the same masks.
    assert np.array_equal(detector.detect(data.test.images[0]), masks[0])
    stacked = detector.detect(np.stack(data.test.images))
    assert stacked.shape == (12, 72, 96) and np.array_equal(stacked, np.stack(masks))
    rgb = np.ascontiguousarray(data.test.images[1][:, :, ::-1])
    assert np.array_equal(detector.detect(rgb, rgb=True), masks[1])


def test_a_file_saved_in_python_is_the_cli_s_and_back(scene, run_cli, tmp_path):
    data = evovis.Dataset(scene)
    detector = evovis.evolve(
        data.train.images, data.train.masks, generations=60, islands=2, progress=False
    )
    path = tmp_path / "mine" / "detector.json"
    path.parent.mkdir()
    detector.save(path)
    # The CLI reads it: evaluate scores it as Python does.
    table = run_cli("evaluate", scene, "--detector", path).stdout
    row = next(line for line in table.splitlines() if line.startswith("mine "))
    cli_mcc = float(row.split()[1])
    assert abs(cli_mcc - detector.scores(data.test.images, data.test.masks)["mcc"]) < 5e-4
    # Its export is the Python one's.
    rust = tmp_path / "detector.rs"
    run_cli("export", path, "--out", rust)
    assert rust.read_text() == detector.to_rust(origin=str(path))
    # And back: the file loads as the same detector.
    again = evovis.load(path)
    assert again.to_json() == detector.to_json()
    assert again.name == "mine"
    assert again.run is None and detector.run["evaluations"] > 0


def test_program_graph_and_rust_describe_the_active_steps(cli_detector):
    detector = evovis.load(cli_detector)
    lines = detector.program.splitlines()
    assert len(lines) == detector.active_steps + 1, lines
    dot = detector.graph_dot()
    assert dot.startswith("digraph") and dot.rstrip().endswith("}")
    rust = detector.to_rust(function_name="find_mug")
    assert "pub fn find_mug(bgr: &opencv::core::Mat)" in rust
    assert repr(detector).startswith("<evovis.Detector")


def test_baselines_train_on_the_same_images_and_score_alike(scene, run_cli):
    data = evovis.Dataset(scene)
    table = run_cli("evaluate", scene).stdout
    for make in [evovis.colour_band, evovis.otsu, evovis.forest]:
        baseline = make(data.train.images, data.train.masks)
        scores = baseline.scores(data.test.images, data.test.masks)
        row = next(line for line in table.splitlines() if line.startswith(baseline.name + " "))
        cli_mcc = float(row[len(baseline.name):].split()[0])
        assert abs(cli_mcc - scores["mcc"]) < 5e-4, (baseline.name, row, scores)
        mask = baseline.detect(data.test.images[0])
        assert mask.shape == (72, 96) and mask.dtype == np.uint8
    # On a red mug a colour band already does well.
    band = evovis.colour_band(data.train.images, data.train.masks)
    assert band.scores(data.test.images, data.test.masks)["mcc"] > 0.8


def test_a_dataset_folder_and_a_generated_one_are_the_same_arrays(scene, tmp_path):
    folder = evovis.Dataset(scene)
    generated = evovis.Dataset.generated(seed=3, width=96, height=72)
    assert len(folder.train) == len(generated.train) == 8
    assert folder.train.names == generated.train.names
    for a, b in zip(folder.test.images, generated.test.images):
        assert np.array_equal(a, b)
    generated.write(tmp_path / "again")
    again = evovis.Dataset(tmp_path / "again")
    assert all(np.array_equal(a, b) for a, b in zip(again.train.masks, folder.train.masks))
    assert again.name == "again" and again.warnings == []
    image = evovis.read_image(scene / "train" / "images" / folder.train.names[0], rgb=True)
    assert np.array_equal(image, folder.train.images[0][:, :, ::-1])
