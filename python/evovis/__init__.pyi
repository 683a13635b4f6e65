"""Type stubs of the evovis package (its native module, evovis._native, re-exported)."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str

#: An image: uint8, shape (height, width, 3), BGR unless rgb=True is passed.
Image = npt.NDArray[np.uint8]
#: A mask: shape (height, width), uint8 (non-zero on the object) or bool (True on it).
Mask = Union[npt.NDArray[np.uint8], npt.NDArray[np.bool_]]
#: Several images: a list (or any sequence) of images, or one array (n, height, width, 3).
Images = Union[Sequence[Image], npt.NDArray[np.uint8]]
#: Several masks: a list of masks, or one array (n, height, width).
Masks = Union[Sequence[Mask], npt.NDArray[Any]]
#: MCC, F1, IoU, precision, recall (floats) and tp, fp, tn, fn (pixel counts).
Scores = Dict[str, float]
StrPath = Union[str, "PathLike[str]"]

class EvovisError(Exception):
    """What evovis could not do (a file, a detector, a spec, the database), in the CLI's words.

    Arrays of the wrong dtype raise TypeError, of the wrong shape ValueError, each naming the
    argument and index (``masks[3]: the mask is 80x60 but its image is 160x120 ...``).
    """

def evolve(
    images: Images,
    masks: Masks,
    *,
    rgb: bool = False,
    seed: int = 1,
    generations: int = 2000,
    nodes: int = 50,
    levels_back: int = 50,
    functions: str = "classic",
    islands: int = 4,
    migration_interval: int = 200,
    lambda_: int = 4,
    mutation: str = "point",
    mutation_rate: float = 0.05,
    target_fitness: float = 1.0,
    time_budget: Optional[float] = None,
    augment: int = 3,
    holdout: bool = True,
    holdout_variation: int = 0,
    check_every: int = 50,
    holdout_tolerance: float = 0.005,
    baseline_start: bool = True,
    early_rejection: bool = True,
    test_images: Optional[Images] = None,
    test_masks: Optional[Masks] = None,
    progress: bool = True,
    name: str = "evolved",
) -> Detector:
    """Evolves a CGP-IP detector from training images and their masks, as ``evovis evolve``
    does: the same settings with the same defaults, and the same seed gives the same genome.

    A quarter of the images are held out to choose the detector on (``holdout=False``: none);
    evolution fits the rest as they are and, in a second arm, with ``augment`` relit copies of
    each; island 0 starts from the best colour band or Otsu threshold written as a genome
    (``baseline_start=False``: random).

    Args:
        images: uint8 (height, width, 3) arrays, BGR (``rgb=True``: RGB). Non-contiguous arrays
            are copied; other dtypes raise TypeError, other shapes ValueError.
        masks: (height, width) arrays, uint8 non-zero or bool True on the object, one per image
            and of its size.
        seed: every random choice of the run (relit copies included).
        generations: the generation budget.
        nodes: nodes per genome. levels_back: how far back a connection may reach.
        functions: "classic" (CGP-IP's set) or "shape" (with the shape-aware functions:
            regions kept by area, circularity, aspect or solidity, holes filled, distances,
            Hough circles and lines, watershed).
        islands: independent (1+lambda) lineages. migration_interval: every this many
            generations the best island's parent replaces the worst's.
        lambda_: offspring per island per generation (``lambda`` is a Python keyword).
        mutation: "point" (every gene redrawn with ``mutation_rate``) or "single_active".
        target_fitness: stop once training MCC reaches this.
        time_budget: stop after this many seconds of evolution.
        holdout_variation: reposed copies (turned, scaled, mirrored, shifted) of every
            held-out image scored with it, so that choosing sees views unlike the training
            views' layout.
        check_every: score every island's parent on the held-out images this often.
        holdout_tolerance: candidates within this holdout MCC of the best count as equal, and
            the simplest of them is chosen.
        early_rejection: stop evaluating an offspring once it cannot beat its parent (exact).
        test_images, test_masks: scored at the end into ``Detector.test_scores`` (never used to
            choose).
        progress: a progress line on sys.stderr.
        name: the detector's name.

    Ctrl-C stops evolution and returns the best detector so far (``stop_reason`` is
    ``"Interrupted"``). The GIL is released while evolving; evolution uses every core.
    """

def defaults() -> Dict[str, Any]:
    """``evovis evolve``'s defaults, by ``evolve``'s keyword names."""

def load(path: StrPath) -> Detector:
    """Reads a ``detector.json`` written by ``evovis evolve`` or ``Detector.save``."""

class Detector:
    """An evolved CGP-IP detector: a small program of OpenCV operations on image channels."""

    @property
    def name(self) -> str: ...
    @property
    def program(self) -> str:
        """The active steps in evaluation order, one per line, last the image that becomes the
        mask."""
    @property
    def active_steps(self) -> int: ...
    @property
    def seed(self) -> int: ...
    @property
    def generations(self) -> int: ...
    @property
    def stop_reason(self) -> str:
        """``TargetReached``, ``Generations``, ``TimeBudget`` or ``Interrupted``."""
    @property
    def evolution_secs(self) -> float: ...
    @property
    def train_scores(self) -> Scores:
        """mcc, f1, iou, precision, recall on every training image."""
    @property
    def test_scores(self) -> Optional[Scores]:
        """The same on the test images given to ``evolve``, or None."""
    @property
    def history(self) -> Dict[str, npt.NDArray[Any]]:
        """``generation``, ``fitness`` (training MCC of the best parent) and ``active_steps``
        over the run, as NumPy arrays (plot fitness against generation)."""
    @property
    def run(self) -> Optional[Dict[str, float]]:
        """Of a detector ``evolve`` just made: ``evaluations`` (individual x image),
        ``wall_secs``, ``evaluations_per_sec``, ``spared_by_early_rejection``,
        ``spared_as_identical`` (the CLI's ``stopped:`` line); None for one read from a file."""
    @overload
    def detect(self, images: Image, *, rgb: bool = False) -> npt.NDArray[np.uint8]: ...
    @overload
    def detect(self, images: Sequence[Image], *, rgb: bool = False) -> List[npt.NDArray[np.uint8]]: ...
    def detect(self, images: Any, *, rgb: bool = False) -> Any:
        """The mask (uint8, 0 or 255, height x width) of an image; of a list of images, a list
        of masks; of an (n, height, width, 3) array, an (n, height, width) array. Several
        images run in parallel. The masks equal ``evovis detect``'s bit for bit."""
    def scores(self, images: Images, masks: Masks, *, rgb: bool = False) -> Scores:
        """MCC, F1, IoU, precision, recall (and tp, fp, tn, fn) over every pixel, as
        ``evovis evaluate`` counts them."""
    def save(self, path: StrPath) -> None:
        """Writes the detector file every ``evovis`` command reads (atomically)."""
    def to_json(self) -> str: ...
    def to_rust(self, function_name: str = "detect", origin: Optional[str] = None) -> str:
        """A self-contained Rust module needing only the opencv crate (``evovis export``):
        ``pub fn detect(bgr: &Mat) -> opencv::Result<Mat>``."""
    def graph_dot(self, title: Optional[str] = None) -> str:
        """The active graph in Graphviz DOT (``evovis show``'s graph.dot)."""

class Baseline:
    """A simple detector trained on the same images, to compare with."""

    @property
    def name(self) -> str: ...
    @overload
    def detect(self, images: Image, *, rgb: bool = False) -> npt.NDArray[np.uint8]: ...
    @overload
    def detect(self, images: Sequence[Image], *, rgb: bool = False) -> List[npt.NDArray[np.uint8]]: ...
    def detect(self, images: Any, *, rgb: bool = False) -> Any:
        """As ``Detector.detect``."""
    def scores(self, images: Images, masks: Masks, *, rgb: bool = False) -> Scores:
        """As ``Detector.scores``."""

def colour_band(images: Images, masks: Masks, *, rgb: bool = False) -> Baseline:
    """The best single channel (R, G, B, H, S, V, grey) and band of values on the images."""

def otsu(images: Images, masks: Masks, *, rgb: bool = False) -> Baseline:
    """Otsu's threshold on the best channel."""

def forest(images: Images, masks: Masks, *, seed: int = 0, rgb: bool = False) -> Baseline:
    """An ilastik-style random forest on per-pixel filter features (pixel draw and trees from
    ``seed``)."""

class Split:
    """One split of a dataset, in file-name order."""

    @property
    def images(self) -> List[npt.NDArray[np.uint8]]:
        """uint8 (height, width, 3), BGR."""
    @property
    def masks(self) -> List[npt.NDArray[np.uint8]]:
        """uint8 (height, width), non-zero on the object."""
    @property
    def names(self) -> List[str]: ...
    def __len__(self) -> int: ...

class Dataset:
    """A dataset folder (``train/`` and ``test/``, each ``images/`` and ``masks/``, PNG files of
    the same names), read as ``evovis evolve`` reads it."""

    def __init__(self, path: StrPath) -> None: ...
    @staticmethod
    def generated(*, seed: int = 0, width: int = 160, height: int = 120, palette: str = "red_mug") -> Dataset:
        """A generated tabletop scene (8 train, 12 test images), as ``evovis generate`` makes
        it; palette "red_mug", "grey_on_grey", "same_colour" or "textured"."""
    @property
    def name(self) -> str: ...
    @property
    def train(self) -> Split: ...
    @property
    def test(self) -> Split: ...
    @property
    def warnings(self) -> List[str]:
        """What is worth knowing but does not stop a run (an empty mask, no test split)."""
    def write(self, path: StrPath) -> None:
        """Writes it in the folder layout."""

def read_image(path: StrPath, *, rgb: bool = False) -> npt.NDArray[np.uint8]:
    """An image file as uint8 (height, width, 3), BGR unless rgb=True."""

def read_mask(path: StrPath) -> npt.NDArray[np.uint8]:
    """A mask file as uint8 (height, width)."""

class Results:
    """A results database: a SQLite file, ``sqlite://...`` or ``postgres://...`` (the CLI's
    ``--db``)."""

    def __init__(self, db: str, *, create: bool = False) -> None:
        """Opens it; a SQLite file that does not exist is an error unless ``create=True``."""
    @property
    def location(self) -> str: ...
    def query(self, sql: str, *, time_limit: Optional[float] = 60.0) -> List[Dict[str, Any]]:
        """One read-only SQL statement (``evovis query``; views job_results, action_gains):
        rows as dicts by column name. The database ends it after ``time_limit`` seconds
        (None or 0: no limit)."""
    def columns(self, sql: str, *, time_limit: Optional[float] = 60.0) -> Dict[str, npt.NDArray[Any]]:
        """The same by column: int64 arrays where every value is an integer, float64 where
        every value is a number (NULL as NaN), object arrays otherwise."""
    @overload
    def status(self) -> List[Dict[str, Any]]: ...
    @overload
    def status(self, job: int) -> Dict[str, Any]: ...
    def status(self, job: Optional[int] = None) -> Any:
        """Every job (``evovis status``), or one job with its ``actions``."""
    def submit(
        self, spec: Union[StrPath, str], *, sweep: Sequence[str] = ..., store: Optional[str] = ...
    ) -> Dict[str, Any]:
        """Queues a spec's jobs (``evovis submit``): a spec file's path or the spec's TOML text;
        ``sweep`` as ``--sweep`` (``["seed=1,2,3"]``). Returns ``experiment`` and ``jobs`` ids.
        Workers (``evovis worker``) run them. A scene whose own MJCF reads files (meshes,
        textures) sends them to ``store`` (the workers' ``--store``)."""
    def cancel(self, job: int) -> str:
        """Cancels a job (``evovis cancel``): what it was, or ``already ...`` if it had ended."""
    def detector(self, id: int) -> Detector:
        """A detector a job stored (its id in the detectors table)."""
