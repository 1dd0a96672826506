"""Structure from motion with COLMAP through pycolmap: SIFT features with one shared camera,
sequential (with loop detection) or exhaustive matching, incremental or global mapping, largest model.

Loop detection needs a visual vocabulary; none is downloaded: a small one is trained on the
capture's own descriptors (COLMAP's ``VisualIndex``), which is what loop detection needs to
recognise places seen earlier in the same video.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator

import numpy as np

from nerftwin.capture.focal import FocalStart, apply_focal_start, estimate_focal_start, given_focal_start
from nerftwin.capture.sfm_progress import counting_rows, sequential_pair_count
from nerftwin.capture.verify import TwoViewPairs
from nerftwin.device import colmap_device
from nerftwin.errors import InputError, PoseError

MATCHERS = ("auto", "sequential", "exhaustive")
MAPPERS = ("auto", "incremental", "global")
"""Mappers: COLMAP's incremental one, pycolmap's global one (GLOMAP), or auto (incremental)."""
SFM_CAMERA_MODELS = ("OPENCV", "PINHOLE", "SIMPLE_RADIAL", "SIMPLE_PINHOLE", "RADIAL")
DEVICES = ("auto", "cpu", "cuda")
MIN_REGISTERED = 3
"""Fewer registered images than this is a failure."""
MIN_FEATURES_PER_IMAGE = 30
"""A median below this many SIFT features per image means the images are (nearly) textureless."""
SIFT_PEAK_THRESHOLD = 0.02 / 3
"""COLMAP's SIFT peak threshold (contrast of a difference-of-Gaussian extremum, 0.02 over 3 levels an octave)."""
LOW_CONTRAST_FEATURES = 256
"""A median below this many SIFT features per image at COLMAP's peak threshold: the images are low in contrast (a
dark floor, matte parts at a few hundred pixels), and extraction runs again at ``LOW_CONTRAST_PEAK_THRESHOLD``."""
LOW_CONTRAST_PEAK_THRESHOLD = 0.001
"""SIFT peak threshold of the second extraction. On a 192-pixel tabletop video on a black floor (55 frames): 38
features an image and no model at COLMAP's threshold; 161 and 54 frames registered (two models) at this one."""
THREADS_VARIABLE = "NERFTWIN_COLMAP_THREADS"
"""Environment variable with COLMAP's default CPU threads (unset: all cores). One thread makes a run repeatable
whatever else the machine does: with several, bundle adjustment sums in an order that depends on timing."""


def colmap_threads(num_threads: int) -> int:
    """COLMAP's CPU threads for the option ``num_threads``: itself unless -1, then ``$NERFTWIN_COLMAP_THREADS``
    when set, else -1 (all cores).

    Raises:
        InputError: the variable is set to something other than a positive whole number or -1.
    """
    value = os.environ.get(THREADS_VARIABLE, "").strip()
    if num_threads != -1 or not value:
        return num_threads
    try:
        threads = int(value)
    except ValueError:
        threads = 0
    if threads < 1 and threads != -1:
        raise InputError(f"{THREADS_VARIABLE} must be a positive whole number (or -1: all cores), got {value!r}")
    return threads


@dataclass
class SfmConfig:
    """Options of the COLMAP structure-from-motion stage."""

    matcher: str = "auto"
    """Image pairs to match: "sequential" (video order, with loop detection), "exhaustive" (all
    pairs, photo sets) or "auto" (sequential when frames.json says the frames come from a video)."""
    camera_model: str = "SIMPLE_RADIAL"
    """COLMAP camera model shared by all images: SIMPLE_RADIAL (one focal length, k1; COLMAP's default), OPENCV
    (fx, fy, k1, k2, p1, p2), PINHOLE, SIMPLE_PINHOLE or RADIAL. OPENCV's free aspect ratio and tangential terms are
    poorly held by small or narrow-angle sets: on temple (16 photos, 24° view) it registered 4 and drifted to
    fx 853 / fy 1461 px, SIMPLE_RADIAL 13 at 0.85° with f 1525 px (true 1520); transforms.json stores either as
    OPENCV."""
    max_features: int = 8192
    """Most SIFT features kept per image."""
    max_image_size: int = 3200
    """Images are downscaled to this longest side for feature extraction (poses stay full size)."""
    device: str = "auto"
    """"cuda" for GPU SIFT (needs a CUDA build of pycolmap), "cpu", or "auto"."""
    overlap: int = 10
    """Sequential matching with COLMAP's quadratic overlap: each frame is matched with the frames
    2^k ahead, k < overlap (pycolmap 4.2 then makes no pairs 3, 5, 6, 7, 9, … frames apart); also the
    verification's sequence window (pairs further apart are non-sequential)."""
    loop_detection: bool = True
    """Sequential matching: also match frames that look alike (vocabulary-tree retrieval)."""
    loop_detection_period: int = 10
    """Sequential matching: every this many frames, look for loops."""
    loop_detection_num_images: int = 50
    """Sequential matching: frames retrieved per loop query."""
    vocab_words: int = 4096
    """Largest number of visual words of the capture's own vocabulary (loop detection)."""
    vocab_train_descriptors: int = 100_000
    """Most descriptors the vocabulary is trained on (a random subset)."""
    num_threads: int = -1
    """CPU threads for COLMAP (-1: ``$NERFTWIN_COLMAP_THREADS`` when set, else all cores)."""
    seed: int = 0
    """Random seed of COLMAP's RANSAC and mapper, for repeatable runs."""
    mapper: str = "auto"
    """"incremental" (COLMAP's), "global" (pycolmap's GLOMAP: rotation averaging, then global
    positioning) or "auto" (incremental: as fast on the captures measured, and the one the
    verification was tuned on)."""


@dataclass
class SfmResult:
    """What a structure-from-motion run produced.

    Attributes:
        model_path: folder of the chosen (largest) model; None when the mapping made none (``map_error``).
        database_path: the COLMAP database.
        model_sizes: registered images per model, in COLMAP's order.
        n_images: images given to COLMAP.
        matcher: the matcher used ("sequential" or "exhaustive").
        device: the device used ("cpu" or "cuda").
        median_features: median SIFT features per image.
        timings: seconds per step ("extract", "match", "map").
        mapper: the mapper used ("incremental" or "global").
        loop_detection: sequential matching also matched frames that look alike.
        focal_start: the focal length mapping started from, and how it was found (:mod:`nerftwin.capture.focal`).
        map_error: why the mapping made no model of ``MIN_REGISTERED`` images (None when it did): the
            features and matches are there for the repair (:mod:`nerftwin.capture.repair`) to map again.
    """

    model_path: Path | None
    database_path: Path
    model_sizes: list[int]
    n_images: int
    matcher: str
    device: str
    median_features: float
    timings: dict[str, float] = field(default_factory=dict)
    mapper: str = "incremental"
    loop_detection: bool = False
    focal_start: FocalStart | None = None
    map_error: str | None = None
    peak_threshold: float = SIFT_PEAK_THRESHOLD
    """SIFT peak threshold the features were found at (``extract_features``)."""


def check_config(config: SfmConfig) -> None:
    """Raise InputError for out-of-range options."""
    if config.matcher not in MATCHERS:
        raise InputError(f"--matcher must be one of {', '.join(MATCHERS)}, got {config.matcher!r}")
    if config.mapper not in MAPPERS:
        raise InputError(f"--mapper must be one of {', '.join(MAPPERS)}, got {config.mapper!r}")
    if config.camera_model.upper() not in SFM_CAMERA_MODELS:
        raise InputError(f"--camera-model must be one of {', '.join(SFM_CAMERA_MODELS)}, got {config.camera_model!r}")
    if config.device not in DEVICES:
        raise InputError(f"--device must be one of {', '.join(DEVICES)}, got {config.device!r}")
    if config.max_features < 64:
        raise InputError(f"--max-features must be at least 64, got {config.max_features}")
    if config.num_threads < 1 and config.num_threads != -1:
        raise InputError(f"--num-threads must be a positive whole number or -1 (all cores), got {config.num_threads}")
    colmap_threads(config.num_threads)  # a bad $NERFTWIN_COLMAP_THREADS fails here, before any work
    if config.overlap < 1 or config.loop_detection_period < 1 or config.loop_detection_num_images < 1:
        raise InputError("overlap, loop_detection_period and loop_detection_num_images must be at least 1")


def resolve_matcher(matcher: str, is_video: bool) -> str:
    """The matcher "auto" stands for: sequential for a video's frames, exhaustive for photos."""
    if matcher == "auto":
        return "sequential" if is_video else "exhaustive"
    return matcher


def resolve_mapper(mapper: str) -> str:
    """The mapper "auto" stands for: incremental."""
    return "incremental" if mapper == "auto" else mapper


@contextlib.contextmanager
def quiet_colmap(level: int = 2) -> Iterator[None]:
    """Silence COLMAP's INFO / WARNING log lines (glog) for the duration."""
    import pycolmap

    old = pycolmap.logging.minloglevel
    pycolmap.logging.minloglevel = level
    try:
        yield
    finally:
        pycolmap.logging.minloglevel = old


@contextlib.contextmanager
def stderr_to_devnull() -> Iterator[None]:
    """Redirect the process's C-level stderr (faiss prints clustering advice there; COLMAP's bundle adjuster logs
    its INFO lines there whatever glog's level)."""
    try:
        fd = os.dup(2)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 2)
            try:
                yield
            finally:
                os.dup2(fd, 2)
    finally:
        os.close(fd)


def build_vocabulary(database_path: Path, out_path: Path, config: SfmConfig) -> Path:
    """Train a visual vocabulary on the database's SIFT descriptors and write it (for loop detection).

    Returns:
        ``out_path``.
    """
    import pycolmap

    rng = np.random.default_rng(config.seed)
    with pycolmap.Database.open(str(database_path)) as db:
        descriptors = [db.read_descriptors(im.image_id).data for im in db.read_all_images()]
    data = (
        np.concatenate([d for d in descriptors if len(d)], axis=0)
        if any(len(d) for d in descriptors)
        else np.zeros((0, 128), np.uint8)
    )
    if len(data) > config.vocab_train_descriptors:
        data = data[rng.choice(len(data), config.vocab_train_descriptors, replace=False)]
    words = int(np.clip(len(data) // 40, 16, config.vocab_words))
    if len(data) < 2 * words:
        raise PoseError("too few SIFT features to build a vocabulary for loop detection; use --matcher exhaustive")
    index = pycolmap.VisualIndex.create(128, 64)
    options = pycolmap.VisualIndex.BuildOptions()
    options.num_visual_words = words
    options.num_iterations = 20
    options.num_rounds = 1
    options.num_checks = min(256, words)
    options.num_threads = colmap_threads(config.num_threads)
    pycolmap.set_random_seed(config.seed)
    with stderr_to_devnull():
        index.build(
            options, pycolmap.FeatureDescriptorsFloat(pycolmap.FeatureExtractorType.SIFT, data.astype(np.float32))
        )
    index.write(str(out_path))
    return out_path


def run_sfm(
    image_dir: str | os.PathLike[str],
    image_names: list[str],
    work_dir: str | os.PathLike[str],
    config: SfmConfig,
    is_video: bool = False,
    on_step: Callable[[str], None] | None = None,
    on_registered: Callable[[int], None] | None = None,
    on_progress: Callable[[int, int], None] | None = None,
    focal_px: float | None = None,
    fov_deg: float | None = None,
) -> SfmResult:
    """Run feature extraction, matching and mapping (``config.mapper``); return the largest model (or, when the
    mapping made none, the features and matches with ``map_error`` saying why).

    Args:
        image_dir: folder the image names are relative to.
        image_names: (N) images to use, in filming order for a video.
        work_dir: folder for the database and the models (created; must be empty or absent).
        is_video: the images are a video's frames (``matcher="auto"`` then matches sequentially).
        on_step: called with "extract", "match", "map" as each step starts.
        on_registered: called with the number of images registered so far while mapping.
        on_progress: called about twice a second with (done, total) of the running extraction (images) or
            matching (image pairs; a sequential matcher's total leaves out loop-detection pairs).
        focal_px, fov_deg: the camera's focal length in pixels, or its horizontal field of view, when known: the
            mapping starts from it (:func:`nerftwin.capture.focal.given_focal_start`); else from the one the
            image pairs agree on, or COLMAP's (:func:`nerftwin.capture.focal.estimate_focal_start`).

    Raises:
        PoseError: the images are (nearly) textureless or no features matched; the message says what to try.
    """
    import pycolmap

    check_config(config)
    if len(image_names) < MIN_REGISTERED:
        raise InputError(f"structure from motion needs at least {MIN_REGISTERED} images, got {len(image_names)}")
    device_name = colmap_device(config.device)
    matcher = resolve_matcher(config.matcher, is_video)
    work = Path(work_dir)
    work.mkdir(parents=True, exist_ok=True)
    database = work / "database.db"
    timings: dict[str, float] = {}
    pycolmap.set_random_seed(config.seed)

    with quiet_colmap():
        start = time.perf_counter()
        if on_step:
            on_step("extract")
        median_features, peak_threshold = extract_features(
            image_dir, image_names, database, config, on_progress=on_progress
        )
        timings["extract"] = time.perf_counter() - start
        start = time.perf_counter()
        if on_step:
            on_step("match")
        loop_detection = match_features(database, len(image_names), work, config, matcher, on_progress)
        if focal_px is not None or fov_deg is not None:
            focal_start = given_focal_start(database, focal_px, fov_deg)
        else:
            focal_start = estimate_focal_start(database)
            apply_focal_start(database, focal_start)
        timings["match"] = time.perf_counter() - start

    if on_step:
        on_step("map")
    mapper = resolve_mapper(config.mapper)
    start = time.perf_counter()
    try:
        mapped: MapResult | None = map_images(
            database, image_dir, work / "sparse", config, mapper, on_registered=on_registered
        )
    except (PoseError, RuntimeError) as error:  # too few registered, or COLMAP gave up: the repair maps again
        mapped, map_error = None, str(error)
    else:
        map_error = None
    timings["map"] = time.perf_counter() - start
    return SfmResult(
        model_path=None if mapped is None else mapped.model_path,
        database_path=database,
        model_sizes=[] if mapped is None else mapped.model_sizes,
        n_images=len(image_names),
        matcher=matcher,
        device=device_name,
        median_features=median_features,
        peak_threshold=peak_threshold,
        timings=timings,
        mapper=mapper,
        loop_detection=loop_detection,
        focal_start=focal_start,
        map_error=map_error,
    )


def extract_features(
    image_dir: str | os.PathLike[str],
    image_names: list[str],
    database: Path,
    config: SfmConfig,
    per_image_camera: bool = False,
    on_progress: Callable[[int, int], None] | None = None,
) -> tuple[float, float]:
    """SIFT features of ``image_names`` into ``database`` (one shared camera of ``config.camera_model``, or one
    camera per image with ``per_image_camera``); returns the median features per image and the SIFT peak threshold
    they were found at: COLMAP's, or ``LOW_CONTRAST_PEAK_THRESHOLD`` when COLMAP's found fewer than
    ``LOW_CONTRAST_FEATURES`` an image (median) and the lower one more.

    Raises:
        PoseError: an image could not be read, or the images are (nearly) textureless.
    """
    median_features = _extract(
        image_dir, image_names, database, config, per_image_camera, SIFT_PEAK_THRESHOLD, on_progress
    )
    threshold = SIFT_PEAK_THRESHOLD
    if median_features < min(LOW_CONTRAST_FEATURES, config.max_features):
        again = database.with_name(database.stem + "_low_contrast" + database.suffix)
        low = _extract(
            image_dir, image_names, again, config, per_image_camera, LOW_CONTRAST_PEAK_THRESHOLD, on_progress
        )
        if low > median_features:
            again.replace(database)
            median_features, threshold = low, LOW_CONTRAST_PEAK_THRESHOLD
        else:
            again.unlink(missing_ok=True)
    if median_features < MIN_FEATURES_PER_IMAGE:
        raise PoseError(
            f"the images have only {median_features:.0f} SIFT features each (median); "
            "they look textureless or blurred. "
            "Film a textured scene (or add texture), use sharper or larger frames, "
            "or give known poses with --from-csv"
        )
    return median_features, threshold


def _extract(
    image_dir: str | os.PathLike[str],
    image_names: list[str],
    database: Path,
    config: SfmConfig,
    per_image_camera: bool,
    peak_threshold: float,
    on_progress: Callable[[int, int], None] | None,
) -> float:
    """One SIFT extraction into a new ``database`` at ``peak_threshold``; the median features per image."""
    import pycolmap

    database.unlink(missing_ok=True)
    device_name = colmap_device(config.device)
    reader = pycolmap.ImageReaderOptions()
    reader.camera_model = config.camera_model.upper()
    extraction = pycolmap.FeatureExtractionOptions()
    extraction.sift.max_num_features = config.max_features
    extraction.sift.peak_threshold = peak_threshold
    extraction.max_image_size = config.max_image_size
    extraction.num_threads = colmap_threads(config.num_threads)
    extraction.use_gpu = device_name == "cuda"
    with counting_rows(database, "keypoints", len(image_names), on_progress):
        pycolmap.extract_features(
            str(database),
            str(image_dir),
            image_names=list(image_names),
            camera_mode=pycolmap.CameraMode.PER_IMAGE if per_image_camera else pycolmap.CameraMode.SINGLE,
            reader_options=reader,
            extraction_options=extraction,
            device=pycolmap.Device.cuda if device_name == "cuda" else pycolmap.Device.cpu,
        )
    with pycolmap.Database.open(str(database)) as db:
        counts = {im.name: db.num_keypoints_for_image(im.image_id) for im in db.read_all_images()}
    skipped = [n for n in image_names if n not in counts]
    if skipped:
        raise PoseError(
            f"COLMAP could not read {len(skipped)} image(s), first {Path(image_dir) / skipped[0]}; check or remove them"
        )
    return float(np.median(list(counts.values())))


def match_features(
    database: Path,
    n_images: int,
    work: Path,
    config: SfmConfig,
    matcher: str,
    on_progress: Callable[[int, int], None] | None = None,
) -> bool:
    """Match and verify the features in ``database``: ``matcher`` "sequential" (with loop detection, its
    vocabulary built in ``work``) or "exhaustive"; returns whether loop detection ran."""
    import pycolmap

    device_name = colmap_device(config.device)
    device = pycolmap.Device.cuda if device_name == "cuda" else pycolmap.Device.cpu
    matching, verification = matching_options(config, device_name)
    if matcher != "sequential":
        with counting_rows(database, "two_view_geometries", n_images * (n_images - 1) // 2, on_progress):
            pycolmap.match_exhaustive(
                str(database), matching_options=matching, verification_options=verification, device=device
            )
        return False
    pairing = sequential_pairing(config)
    loop_detection = config.loop_detection and n_images > config.overlap + 1
    if loop_detection:
        pairing.loop_detection = True
        pairing.vocab_tree_path = str(build_vocabulary(database, work / "vocabulary.bin", config))
        pairing.loop_detection_period = config.loop_detection_period
        pairing.loop_detection_num_images = config.loop_detection_num_images
        pairing.loop_detection_num_checks = min(64, config.vocab_words)
    with counting_rows(database, "two_view_geometries", sequential_pair_count(n_images, config.overlap), on_progress):
        pycolmap.match_sequential(
            str(database),
            matching_options=matching,
            pairing_options=pairing,
            verification_options=verification,
            device=device,
        )
    return loop_detection


def matching_options(config: SfmConfig, device_name: str) -> tuple[Any, Any]:
    """COLMAP's matching and two-view verification options for a resolved device ("cpu" or "cuda")."""
    import pycolmap

    matching = pycolmap.FeatureMatchingOptions()
    matching.num_threads = colmap_threads(config.num_threads)
    matching.use_gpu = device_name == "cuda"
    verification = pycolmap.TwoViewGeometryOptions()
    verification.ransac.random_seed = config.seed
    return matching, verification


def sequential_pairing(config: SfmConfig) -> "pycolmap.SequentialPairingOptions":  # noqa: F821
    """COLMAP's sequential pairing (quadratic overlap: frames 2^k ahead, k < ``overlap``), loop detection off."""
    import pycolmap

    pairing = pycolmap.SequentialPairingOptions()
    pairing.overlap = config.overlap
    pairing.quadratic_overlap = True
    pairing.loop_detection = False
    pairing.num_threads = colmap_threads(config.num_threads)
    return pairing


@dataclass
class MapResult:
    """What one mapping run produced.

    Attributes:
        model_path: folder of the largest model.
        model_sizes: registered images per model, in COLMAP's order.
        seconds: time the mapping took.
    """

    model_path: Path
    model_sizes: list[int]
    seconds: float


def map_images(
    database_path: str | os.PathLike[str],
    image_dir: str | os.PathLike[str],
    output_dir: str | os.PathLike[str],
    config: SfmConfig,
    mapper: str = "incremental",
    init_pair: tuple[int, int] | None = None,
    on_registered: Callable[[int], None] | None = None,
) -> MapResult:
    """Map the database's verified matches into models with COLMAP's incremental or pycolmap's global mapper.

    Args:
        database_path: a COLMAP database with features and verified matches.
        image_dir: the images' folder.
        output_dir: models are written to ``output_dir/<k>`` (created).
        mapper: "incremental" or "global".
        init_pair: database image ids of the incremental mapper's initial pair (None: COLMAP's choice).
        on_registered: called with the number of images registered so far (incremental mapper).

    Raises:
        PoseError: fewer than ``MIN_REGISTERED`` images registered in the largest model (the message says how
            many: the repair names it beside its other attempts).
    """
    import pycolmap

    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    with pycolmap.Database.open(str(database_path)) as db:
        n_images = db.num_images()
    pycolmap.set_random_seed(config.seed)
    start = time.perf_counter()
    with quiet_colmap():
        if mapper == "global":
            global_options = pycolmap.GlobalPipelineOptions()
            global_options.num_threads = colmap_threads(config.num_threads)
            global_options.random_seed = config.seed
            global_options.min_model_size = MIN_REGISTERED
            global_options.multiple_models = True
            global_options.mapper.global_positioning.use_gpu = pycolmap.has_cuda
            models = pycolmap.global_mapping(str(database_path), str(image_dir), str(out), global_options)
        elif mapper == "incremental":
            options = pycolmap.IncrementalPipelineOptions()
            options.num_threads = colmap_threads(config.num_threads)
            options.random_seed = config.seed
            options.min_model_size = MIN_REGISTERED
            options.multiple_models = True
            if init_pair is not None:
                options.init_image_id1, options.init_image_id2 = (int(k) for k in init_pair)
            registered = [0]

            def next_image() -> None:
                registered[0] += 1
                if on_registered:
                    on_registered(registered[0])

            models = pycolmap.incremental_mapping(
                str(database_path), str(image_dir), str(out), options=options, next_image_callback=next_image
            )
        else:
            raise InputError(f"the mapper must be incremental or global, got {mapper!r}")
    seconds = time.perf_counter() - start
    sizes = [models[k].num_reg_images() for k in sorted(models)]
    if not sizes or max(sizes) < MIN_REGISTERED:
        best = max(sizes) if sizes else 0
        raise PoseError(f"registered only {best} of {n_images} images")
    best_key = sorted(models)[int(np.argmax(sizes))]
    return MapResult(out / str(best_key), sizes, seconds)


def sequential_pairs(database_path: str | os.PathLike[str], config: SfmConfig) -> set[int]:
    """COLMAP pair ids of the pairs sequential matching without loop detection makes (images in name order)."""
    import pycolmap

    with pycolmap.Database.open(str(database_path)) as db:
        pairs = pycolmap.SequentialPairGenerator(sequential_pairing(config), db).all_pairs()
    return {int(pycolmap.image_pair_to_pair_id(a, b)) for a, b in pairs}


def verified_pairs(database_path: str | os.PathLike[str]) -> dict[int, int]:
    """Inlier match count per COLMAP pair id of the database's verified pairs (those with inliers)."""
    import pycolmap

    with pycolmap.Database.open(str(database_path)) as db:
        pair_ids, geometries = db.read_two_view_geometries()
    return {int(p): len(g.inlier_matches) for p, g in zip(pair_ids, geometries) if len(g.inlier_matches)}


def database_image_ids(database_path: str | os.PathLike[str]) -> dict[str, int]:
    """Image id per image name of a COLMAP database."""
    import pycolmap

    with pycolmap.Database.open(str(database_path)) as db:
        return {image.name: int(image.image_id) for image in db.read_all_images()}


def copy_without_pairs(
    database_path: str | os.PathLike[str], target: str | os.PathLike[str], pair_ids: set[int] | list[int]
) -> Path:
    """Copy a COLMAP database leaving out the matches and two-view geometries of ``pair_ids``; return the copy."""
    import pycolmap

    target = Path(target)
    target.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(database_path, target)
    with pycolmap.Database.open(str(target)) as db:
        for pair_id in pair_ids:
            id1, id2 = pycolmap.pair_id_to_image_pair(int(pair_id))
            db.delete_matches(id1, id2)
            db.delete_two_view_geometry(id1, id2)
    return target


def match_exhaustive_rest(database_path: str | os.PathLike[str], config: SfmConfig) -> float:
    """Match every image pair the database has not matched yet (COLMAP skips matched pairs); return the seconds."""
    import pycolmap

    device_name = colmap_device(config.device)
    matching, verification = matching_options(config, device_name)
    start = time.perf_counter()
    with quiet_colmap():
        pycolmap.match_exhaustive(
            str(database_path),
            matching_options=matching,
            verification_options=verification,
            device=pycolmap.Device.cuda if device_name == "cuda" else pycolmap.Device.cpu,
        )
    return time.perf_counter() - start


TWO_VIEW_CONFIGS = ("CALIBRATED", "UNCALIBRATED", "PLANAR", "PANORAMIC", "PLANAR_OR_PANORAMIC")
"""Two-view geometry configurations a relative pose can be decomposed from (COLMAP's)."""


def read_two_view_pairs(
    database_path: str | os.PathLike[str],
    model_path: str | os.PathLike[str],
    names: list[str],
    positions: np.ndarray,
    window: int,
) -> TwoViewPairs:
    """The verified image pairs matched beyond the sequence window, with their own relative rotation and matches.

    COLMAP's database stores each verified pair's F, E or H and its inlier matches, not its
    relative pose (unless matched with ``compute_relative_pose``); the pose is decomposed here
    from them (``pycolmap.estimate_two_view_geometry_pose``: cheirality picks the solution) with
    the model's refined cameras, so it owes nothing to the model's poses. The inlier matches are
    returned undistorted and normalised by the same cameras.

    Args:
        database_path: the COLMAP database the model was mapped from.
        model_path: the COLMAP model folder (its cameras are used).
        names: (N) registered image names as COLMAP knows them, in the order of the poses checked.
        positions: (N,) their places in filming (or name) order.
        window: pairs at most this far apart in ``positions`` are sequential and left out.

    Returns:
        A :class:`~nerftwin.capture.verify.TwoViewPairs` indexing ``names``.
    """
    import pycolmap

    positions = np.asarray(positions, dtype=np.int64)
    reconstruction = pycolmap.Reconstruction(str(model_path))
    images = (reconstruction.image(i) for i in reconstruction.reg_image_ids())
    cameras = {image.name: image.camera for image in images}
    index = {name: k for k, name in enumerate(names) if name in cameras}
    valid = {int(getattr(pycolmap.TwoViewGeometryConfiguration, c)) for c in TWO_VIEW_CONFIGS}
    first, second, rotations, matches, focal = [], [], [], [], []
    with pycolmap.Database.open(str(database_path)) as db:
        name_of = {image.image_id: image.name for image in db.read_all_images()}
        keypoints: dict[int, np.ndarray] = {}

        def points(image_id: int) -> np.ndarray:
            if image_id not in keypoints:
                keypoints[image_id] = np.asarray(db.read_keypoints(image_id), dtype=np.float64)[:, :2]
            return keypoints[image_id]

        pair_ids, geometries = db.read_two_view_geometries()
        for pair_id, geometry in zip(pair_ids, geometries):
            id1, id2 = pycolmap.pair_id_to_image_pair(pair_id)
            k1, k2 = index.get(name_of.get(id1, "")), index.get(name_of.get(id2, ""))
            if k1 is None or k2 is None or abs(int(positions[k1] - positions[k2])) <= window:
                continue
            if int(geometry.config) not in valid or len(geometry.inlier_matches) == 0:
                continue
            camera1, camera2 = cameras[names[k1]], cameras[names[k2]]
            if not pycolmap.estimate_two_view_geometry_pose(camera1, points(id1), camera2, points(id2), geometry):
                continue
            pairs = np.asarray(geometry.inlier_matches, dtype=np.int64)
            first.append(k1)
            second.append(k2)
            rotations.append(geometry.cam2_from_cam1.rotation.matrix())
            normalised1 = camera1.cam_from_img(points(id1)[pairs[:, 0]])
            normalised2 = camera2.cam_from_img(points(id2)[pairs[:, 1]])
            matches.append(np.concatenate([normalised1, normalised2], axis=1))
            focal.append(0.5 * (camera1.mean_focal_length() + camera2.mean_focal_length()))
    return TwoViewPairs(
        np.array(first, dtype=np.int64),
        np.array(second, dtype=np.int64),
        np.array(rotations, dtype=np.float64).reshape(-1, 3, 3),
        matches,
        np.array(focal, dtype=np.float64),
    )


def temporary_work_dir(parent: str | os.PathLike[str]) -> Path:
    """A fresh hidden work folder inside ``parent`` (same file system, so results can be renamed in)."""
    Path(parent).mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=".nerftwin_sfm_", dir=parent))


def remove_tree(path: str | os.PathLike[str]) -> None:
    """Remove a work folder, ignoring errors."""
    shutil.rmtree(path, ignore_errors=True)
