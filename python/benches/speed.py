"""The Python package's speed, in figures to compare (run it in a venv with evovis installed):

    python python/benches/speed.py [DATASET ...]

(a) Evaluations per second of the same run from Python (`evovis.evolve`) and from the CLI
    (`evovis evolve`), alternated three times each: the binding should cost nothing noticeable.
    The CLI's figure is the one it prints; Python's is `Detector.run`'s.
(b) The time to evolve 300 generations at a Python CGP-IP's settings (30 nodes, lambda 4, one
    lineage, no relit copies, no holdout, a random start) with evovis and with Kartezio (a
    published Python CGP-IP, `pip install kartezio`, IoU fitness on the same seven channels),
    with each one's test scores. Skipped, saying so, when Kartezio is not installed. (Kartezio
    1.0.2 needs numpy < 2.3 and opencv-python < 5: `pip install kartezio "numpy<2.3"
    "opencv-python<5"`; with NumPy 2.4 it fails at its first genome, with OpenCV 5 in Gabor.)
(c) What evovis reaches at its own defaults (islands, holdout, relit copies, baseline start) in
    the time Kartezio took.

The datasets are folders in the dataset layout; without any, a generated 160x120 scene. The
CLI is EVOVIS_BIN or target/release/evovis.
"""

import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import evovis
import numpy as np

ROOT = Path(__file__).resolve().parents[2]
CLI = Path(os.environ.get("EVOVIS_BIN", ROOT / "target" / "release" / "evovis"))
RUN = dict(generations=400, seed=1)
#: Which figures: EVOVIS_BENCH_PARTS=b skips (a).
PARTS = os.environ.get("EVOVIS_BENCH_PARTS", "ab")


def cli_rate(folder, out):
    done = subprocess.run(
        [str(CLI), "evolve", str(folder), "--out", str(out)]
        + [f"--{k}={v}" for k, v in RUN.items()],
        capture_output=True,
        text=True,
        check=True,
    )
    return float(re.search(r"\(([0-9.]+) evaluations/s", done.stdout).group(1))


def python_rate(data):
    detector = evovis.evolve(data.train.images, data.train.masks, progress=False, **RUN)
    return detector.run["evaluations_per_sec"], detector


def channels(bgr):
    import cv2

    hsv = cv2.cvtColor(bgr, cv2.COLOR_BGR2HSV)
    grey = cv2.cvtColor(bgr, cv2.COLOR_BGR2GRAY)
    b, g, r = cv2.split(bgr)
    h, s, v = cv2.split(hsv)
    return [r, g, b, h, s, v, grey]


def kartezio_run(data, generations, seed):
    from kartezio.core.endpoints import EndpointThreshold
    from kartezio.core.fitness import IoU
    from kartezio.evolution.base import KartezioTrainer
    from kartezio.primitives.matrix import default_matrix_lib

    np.random.seed(seed)
    model = KartezioTrainer(
        n_inputs=7,
        n_nodes=30,
        libraries=default_matrix_lib(),
        endpoint=EndpointThreshold(128),
        fitness=IoU(),
    )
    model.set_mutation_rates(node_rate=0.05, out_rate=0.1)
    x = [channels(i) for i in data.train.images]
    y = [[(m > 0).astype(np.uint8) * 255] for m in data.train.masks]
    started = time.perf_counter()
    model.fit(generations, x, y)
    secs = time.perf_counter() - started
    predicted, _ = model.model.predict([channels(i) for i in data.test.images])
    truth = [m > 0 for m in data.test.masks]
    tp = fp = fn = tn = 0
    for p, t in zip(predicted, truth):
        p = np.asarray(p[0] if isinstance(p, (list, tuple)) else p) > 0
        tp += int(np.sum(p & t))
        fp += int(np.sum(p & ~t))
        fn += int(np.sum(~p & t))
        tn += int(np.sum(~p & ~t))
    denominator = ((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn)) ** 0.5
    return secs, (tp * tn - fp * fn) / denominator if denominator else 0.0


def rates(folder, data, scratch):
    """(a), alternating the CLI and Python three times each."""
    cli, python = [], []
    for k in range(3):
        cli.append(cli_rate(folder, scratch / f"cli{k}"))
        rate, detector = python_rate(data)
        python.append(rate)
    from_cli = json.loads((scratch / "cli0" / "detector.json").read_text())["genome"]
    same = from_cli == json.loads(detector.to_json())["genome"]
    print(
        f"(a) evaluations/s, {RUN['generations']} generations at the defaults: "
        f"CLI {statistics.median(cli):,.0f} (runs {', '.join(f'{c:,.0f}' for c in cli)}), "
        f"Python {statistics.median(python):,.0f} (runs {', '.join(f'{p:,.0f}' for p in python)}); "
        f"Python / CLI = {statistics.median(python) / statistics.median(cli):.3f}; same genome: {same}"
    )


def main(folders):
    if not CLI.is_file():
        sys.exit(f"{CLI}: no evovis binary (cargo build --release -p cli, or set EVOVIS_BIN)")
    scratch = Path(tempfile.mkdtemp(prefix="evovis-bench-"))
    if not folders:
        evovis.Dataset.generated(seed=0).write(scratch / "generated")
        folders = [scratch / "generated"]
    for folder in map(Path, folders):
        data = evovis.Dataset(folder)
        print(f"== {data.name}: {len(data.train)} train, {len(data.test)} test images")
        if "a" in PARTS:
            rates(folder, data, scratch)
        settings = dict(
            generations=300, nodes=30, lambda_=4, islands=1, augment=0, holdout=False,
            baseline_start=False, progress=False,
        )
        try:
            import kartezio  # noqa: F401
        except ImportError:
            print("(b) Kartezio is not installed here (pip install kartezio): not compared")
            continue
        kartezio_run(data, 5, 0)  # numba compiles Kartezio's functions on first use: not timed
        for seed in (1, 2, 3):
            started = time.perf_counter()
            detector = evovis.evolve(data.train.images, data.train.masks, seed=seed, **settings)
            ours = time.perf_counter() - started
            ours_mcc = detector.scores(data.test.images, data.test.masks)["mcc"]
            theirs, theirs_mcc = kartezio_run(data, 300, seed)
            print(
                f"(b) seed {seed}, 300 generations: evovis {ours:.2f} s (test MCC {ours_mcc:.3f}), "
                f"Kartezio {theirs:.2f} s (test MCC {theirs_mcc:.3f}); Kartezio / evovis = {theirs / ours:.1f}x"
            )
            # (c) In Kartezio's time, evovis at its own defaults (islands, holdout, relit copies).
            given = evovis.evolve(
                data.train.images, data.train.masks, seed=seed, time_budget=theirs, progress=False
            )
            print(
                f"(c) seed {seed}, evovis's defaults for Kartezio's {theirs:.2f} s: "
                f"{given.generations} generations, test MCC "
                f"{given.scores(data.test.images, data.test.masks)['mcc']:.3f}"
            )


if __name__ == "__main__":
    main(sys.argv[1:])
