"""evovis.evolve: what it learns on images it did not train on, that it is the CLI's evolver
(the same seed gives the same genome), that Ctrl-C returns the best so far, and that it lets
other Python threads run."""

import json
import os
import re
import signal
import threading

import evovis
import numpy as np
import pytest
from conftest import QUICK


def test_a_detector_evolved_in_python_segments_test_views_it_never_saw(scene):
    data = evovis.Dataset(scene)
    detector = evovis.evolve(
        data.train.images, data.train.masks, generations=300, islands=2, progress=False
    )
    scores = detector.scores(data.test.images, data.test.masks)
    # Measured: test MCC 0.999 on this scene (8 train, 12 test views under other lighting;
    # the run reaches training MCC 1.0 at generation 147 and stops).
    assert scores["mcc"] > 0.9, scores
    assert set(scores) >= {"mcc", "f1", "iou", "precision", "recall", "tp", "fp", "tn", "fn"}
    assert detector.train_scores["mcc"] >= 0.9
    assert detector.test_scores is None
    assert detector.generations <= 300 and detector.stop_reason in ("Generations", "TargetReached")
    history = detector.history
    assert len(history["generation"]) == len(history["fitness"]) > 0
    assert np.all(np.diff(history["fitness"]) >= 0), "a (1+lambda) parent never gets worse"


def test_the_same_seed_gives_the_cli_s_genome(scene, cli_detector):
    data = evovis.Dataset(scene)
    detector = evovis.evolve(data.train.images, data.train.masks, progress=False, **QUICK)
    from_cli = json.loads(cli_detector.read_text())
    from_python = json.loads(detector.to_json())
    assert from_python["genome"] == from_cli["genome"]
    assert from_python["settings"] == from_cli["settings"]
    assert from_python["seed"] == from_cli["seed"] == QUICK["seed"]
    assert from_python["selection"]["chosen"] == from_cli["selection"]["chosen"]
    # The CLI scored its test split into the file; given the same images, so does Python.
    with_test = evovis.evolve(
        data.train.images,
        data.train.masks,
        test_images=data.test.images,
        test_masks=data.test.masks,
        progress=False,
        **QUICK,
    )
    assert json.loads(with_test.to_json())["test"] == from_cli["test"]
    assert json.loads(with_test.to_json())["genome"] == from_cli["genome"]


def test_a_different_seed_gives_another_genome(scene):
    data = evovis.Dataset(scene)
    one = evovis.evolve(data.train.images, data.train.masks, progress=False, **QUICK)
    other = evovis.evolve(
        data.train.images, data.train.masks, progress=False, **{**QUICK, "seed": 5}
    )
    assert json.loads(one.to_json())["genome"] != json.loads(other.to_json())["genome"]


def test_rgb_images_evolve_the_same_detector_as_their_bgr_selves(scene):
    data = evovis.Dataset(scene)
    rgb = [image[:, :, ::-1] for image in data.train.images]  # views, not contiguous
    a = evovis.evolve(data.train.images, data.train.masks, progress=False, **QUICK)
    b = evovis.evolve(rgb, data.train.masks, rgb=True, progress=False, **QUICK)
    assert json.loads(a.to_json())["genome"] == json.loads(b.to_json())["genome"]
    # Bool masks are masks too.
    c = evovis.evolve(
        data.train.images, [m > 0 for m in data.train.masks], progress=False, **QUICK
    )
    assert json.loads(c.to_json())["genome"] == json.loads(a.to_json())["genome"]


def test_the_signature_s_defaults_are_the_cli_s(run_cli):
    import inspect

    help_text = run_cli("evolve", "--help").stdout
    signature = inspect.signature(evovis.evolve)
    library = evovis.defaults()
    flags = {
        "seed": "seed",
        "generations": "generations",
        "nodes": "nodes",
        "levels_back": "levels-back",
        "islands": "islands",
        "migration_interval": "migration-interval",
        "lambda_": "lambda",
        "mutation_rate": "mutation-rate",
        "target_fitness": "target-fitness",
        "augment": "augment",
        "check_every": "check-every",
        "holdout_tolerance": "holdout-tolerance",
        "holdout_variation": "holdout-variation",
    }
    for keyword, flag in flags.items():
        found = re.search(r"--" + flag + r" <[A-Z_]+>\n(?:.*\n)*?.*\[default: ([^\]]+)\]", help_text)
        assert found, f"--{flag} has no default in `evovis evolve --help`"
        cli_default = float(found.group(1))
        assert float(signature.parameters[keyword].default) == cli_default, keyword
        assert float(library[keyword]) == cli_default, keyword
    assert signature.parameters["mutation"].default == library["mutation"] == "point"
    assert signature.parameters["functions"].default == library["functions"] == "classic"
    assert re.search(r"--functions <FUNCTIONS>\n(?:.*\n)*?.*\[default: classic\]", help_text)
    assert signature.parameters["time_budget"].default is None


def test_ctrl_c_stops_evolution_and_returns_the_best_so_far(scene):
    data = evovis.Dataset(scene)
    # Masks of noise: no program fits them perfectly, so only Ctrl-C can stop this run.
    noise = np.random.default_rng(0)
    masks = [noise.random(m.shape) < 0.5 for m in data.train.masks]
    # Ctrl-C after 1.5 s (again every 10 s: evolution ends well within 10 s of one it sees).
    # Python's own SIGINT handler, whatever started us: a process started in the background by
    # a shell ignores SIGINT, and Python then installs none (a CI run started so hung here).
    # The time budget ends a run that sees no Ctrl-C, so the test fails instead of hanging.
    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    done = threading.Event()

    def press():
        wait = 1.5
        while not done.wait(wait):
            os.kill(os.getpid(), signal.SIGINT)
            wait = 10.0

    presser = threading.Thread(target=press)
    presser.start()
    try:
        detector = evovis.evolve(
            data.train.images, masks, generations=10_000_000, progress=False, time_budget=120.0
        )
    finally:
        done.set()
        presser.join()
        signal.signal(signal.SIGINT, previous)
    assert detector.stop_reason == "Interrupted", detector.stop_reason
    assert 0 < detector.generations < 10_000_000
    assert detector.run["wall_secs"] < 60


def test_other_python_threads_run_while_it_evolves(scene):
    data = evovis.Dataset(scene)
    done = threading.Event()
    count = [0]

    def spin():
        while not done.is_set():
            count[0] += 1

    thread = threading.Thread(target=spin)
    thread.start()
    try:
        detector = evovis.evolve(
            data.train.images, data.train.masks, generations=200, progress=False
        )
    finally:
        done.set()
        thread.join()
    # Held for the whole run, the GIL would leave the counter a few thousand at most (it is
    # taken back only a moment every 0.2 s); released, Python counts millions a second.
    assert count[0] > 100_000 * max(1.0, detector.run["wall_secs"]), (count, detector.run)
    assert detector.run["evaluations"] > 0


def test_the_shape_set_is_a_keyword_and_its_name_is_in_the_file(scene):
    data = evovis.Dataset(scene)
    shaped = evovis.evolve(
        data.train.images, data.train.masks, functions="shape", progress=False, **QUICK
    )
    assert json.loads(shaped.to_json())["settings"]["functions"] == "shape"
    classic = evovis.evolve(data.train.images, data.train.masks, progress=False, **QUICK)
    assert "functions" not in json.loads(classic.to_json())["settings"]
    with pytest.raises(ValueError, match=r'functions "shapes": one of "classic", "shape"'):
        evovis.evolve(data.train.images, data.train.masks, functions="shapes", progress=False)
