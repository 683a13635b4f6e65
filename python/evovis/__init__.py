"""evovis from Python: evolve CGP-IP object detectors from a few images, run, score, save and
export them, compare them with simple baselines, and read the experiments of a robot that learns
to see by acting from their results database.

    import evovis
    data = evovis.Dataset.generated(seed=0)          # or evovis.Dataset("path/to/dataset")
    detector = evovis.evolve(data.train.images, data.train.masks, generations=300)
    detector.scores(data.test.images, data.test.masks)["mcc"]
    mask = detector.detect(data.test.images[0])       # H x W uint8, 0 or 255
    detector.save("detector.json")                    # the file `evovis evolve` writes
    print(detector.to_rust())                         # what `evovis export` writes

Images are NumPy uint8 arrays of shape (height, width, 3), BGR as OpenCV reads them (pass
rgb=True for RGB); masks are (height, width) uint8 arrays, non-zero on the object, or bool.
Everything runs in Rust (evovis's own crates) with the GIL released; errors are EvovisError
(or ValueError / TypeError for arrays), with the messages of the `evovis` command.
"""

from ._native import (
    Baseline,
    Dataset,
    Detector,
    EvovisError,
    Results,
    Split,
    __version__,
    colour_band,
    defaults,
    evolve,
    forest,
    load,
    otsu,
    read_image,
    read_mask,
)

__all__ = [
    "Baseline",
    "Dataset",
    "Detector",
    "EvovisError",
    "Results",
    "Split",
    "__version__",
    "colour_band",
    "defaults",
    "evolve",
    "forest",
    "load",
    "otsu",
    "read_image",
    "read_mask",
]
