"""Bad input raises an exception that says what is wrong (the CLI's words where the CLI has
them), and never takes the interpreter down."""

import evovis
import numpy as np
import pytest


@pytest.fixture(scope="module")
def data(scene):
    return evovis.Dataset(scene)


def test_a_mask_of_another_size_names_its_index_and_both_shapes(data):
    masks = list(data.train.masks)
    masks[3] = np.zeros((36, 48), np.uint8)
    with pytest.raises(ValueError) as raised:
        evovis.evolve(data.train.images, masks, generations=1, progress=False)
    assert str(raised.value) == (
        "masks[3]: the mask is 48x36 but its image is 96x72 (shapes (36, 48) and (72, 96, 3))"
    )


def test_the_cli_says_the_same_of_a_dataset_folder(data, run_cli, tmp_path):
    folder = tmp_path / "bad"
    evovis.Dataset.generated(seed=3, width=96, height=72).write(folder)
    small = folder / "train" / "masks" / data.train.names[3]
    # A smaller scene's mask in place of one.
    evovis.Dataset.generated(seed=3, width=48, height=36).write(tmp_path / "small")
    small.write_bytes((tmp_path / "small" / "train" / "masks" / data.train.names[3]).read_bytes())
    said = run_cli("evolve", folder, "--generations", 1, "--out", tmp_path / "o", check=False).stderr
    assert f"{small}: the mask is 48x36 but its image is 96x72" in said
    with pytest.raises(evovis.EvovisError, match=r"the mask is 48x36 but its image is 96x72"):
        evovis.Dataset(folder)


def test_wrong_dtypes_and_shapes_are_refused_by_argument_and_index(data):
    images = list(data.train.images)
    with pytest.raises(TypeError, match=r"^images\[2\]: dtype float64, expected uint8"):
        evovis.evolve(images[:2] + [images[2].astype(np.float64)] + images[3:], data.train.masks, progress=False)
    with pytest.raises(ValueError, match=r"^images\[0\]: shape \(72, 96\), expected \(height, width, 3\)"):
        evovis.evolve([images[0][:, :, 0]] + images[1:], data.train.masks, progress=False)
    with pytest.raises(TypeError, match=r"^masks\[0\]: dtype float32, expected uint8 .* or bool"):
        evovis.evolve(images, [m.astype(np.float32) for m in data.train.masks], progress=False)
    with pytest.raises(ValueError, match=r"^images and masks differ in number: 8 images, 7 masks$"):
        evovis.evolve(images, data.train.masks[:7], progress=False)
    with pytest.raises(ValueError, match=r"^images: one array of shape \(72, 96, 3\)"):
        evovis.evolve(images[0], data.train.masks[0], progress=False)
    with pytest.raises(TypeError, match=r"^images\[0\]: expected a NumPy array .* got a list"):
        evovis.evolve([[1, 2, 3]], data.train.masks[:1], progress=False)
    with pytest.raises(TypeError, match=r"^images: expected a list of NumPy arrays, got a string"):
        evovis.evolve("scene/train", data.train.masks, progress=False)
    with pytest.raises(ValueError, match=r"^mutation \"gaussian\": one of"):
        evovis.evolve(images, data.train.masks, mutation="gaussian", progress=False)
    with pytest.raises(ValueError, match="test_images and test_masks go together"):
        evovis.evolve(images, data.train.masks, test_images=images, progress=False)
    with pytest.raises(ValueError, match=r"^image: shape \(72, 96, 4\)"):
        detector = evovis.colour_band(images, data.train.masks)
        detector.detect(np.zeros((72, 96, 4), np.uint8))


def test_settings_the_evolver_refuses_are_refused_in_the_cli_s_words(data, scene, run_cli, tmp_path):
    said = run_cli("evolve", scene, "--nodes", 0, "--out", tmp_path, check=False).stderr.strip()
    assert said.startswith("error: ")
    with pytest.raises(evovis.EvovisError) as raised:
        evovis.evolve(data.train.images, data.train.masks, nodes=0, progress=False)
    assert str(raised.value) == said[len("error: "):]


def test_missing_files_name_the_path(tmp_path):
    with pytest.raises(evovis.EvovisError, match=r"no-such\.json: cannot read it"):
        evovis.load(tmp_path / "no-such.json")
    (tmp_path / "broken.json").write_text('{"format": "evovis-detector"')
    with pytest.raises(evovis.EvovisError, match=r"broken\.json: not a usable detector file: not JSON"):
        evovis.load(tmp_path / "broken.json")
    with pytest.raises(evovis.EvovisError, match=r"nowhere: no such dataset folder"):
        evovis.Dataset(tmp_path / "nowhere")
    with pytest.raises(evovis.EvovisError, match=r"missing\.png: cannot be read as an image"):
        evovis.read_image(tmp_path / "missing.png")
    with pytest.raises(evovis.EvovisError, match=r"no results database here"):
        evovis.Results(str(tmp_path / "none.db"))
