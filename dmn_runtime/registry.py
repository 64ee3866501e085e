"""The bundled models, one card each: every fact the project states about a bundled name lives here, and every
part (runtime, export, benchmarks, evaluation, tests) reads it from here.

A card says what the artifacts are (their files and sha256), what the network takes and returns (channels, max
disparity and whether it is certain), where it came from (the published Keras file and its sha256, or this
project's training), what reduced precision keeps the accuracy budget (bf16 stages, an int8 artifact), and what
the paper claims for it (speed on a GTX 1080Ti, Table II's EPE). The artifacts carry the same facts in their own
metadata (``contract.ModelMetadata``), which is what a run reads; the card is what the bundle writes and what the
tests hold the artifacts to.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

from dmn_runtime.contract import INPUT_NAMES, OUTPUT_NAME, WHOLE_GRAPH, Stage
from dmn_runtime.errors import ModelError
from dmn_runtime.io.digest import sha256_of
from dmn_runtime.validation.messages import one_line
from dmn_runtime.validation.paths import Input, check_readable_file

# bf16 in the full-resolution tail alone: fp32 up to the 1/8-resolution refine share (cat_10), the left skip
# features (relu_11) and the full-resolution output share of the upsampled features (permute_5); the refine and
# output convolutions in bf16 (-> conv2d_25); their sum, the sigmoid and the scale in fp32. The names are those of
# the fast graph (dmn_export.fast) as torch's exporter writes them. Budget: mean |d - d_fp32| <= 0.1 px and <= 1 %
# of pixels off by more than 1 px, on Middlebury Cones and the bundled sample at full size, 320x180 and a 256x128
# crop (docs/PERFORMANCE.md, "Accuracy budget"). The error follows the weights, hence one plan per card.
BF16_TAIL = (Stage(False, INPUT_NAMES, ("cat_10", "relu_11", "permute_5")),
             Stage(True, ("cat_10", "relu_11", *INPUT_NAMES), ("conv2d_25",)),
             Stage(False, ("permute_5", "conv2d_25"), (OUTPUT_NAME,)))

@dataclass(frozen=True)
class PaperSpeed:
    """A speed the paper (Atienza, ICRA 2018) claims for a model on a GTX 1080Ti."""
    resolution: str  # "WxH"
    hz: float
    words: str


@dataclass(frozen=True)
class TableII:
    """The paper's Table II (EPE px, on its own random 10 % test split; the DispNet, SGM and MC-CNN-fast rows
    quoted there from Mayer et al., CVPR 2016), as transcribed in ../shared/README.md. None = not reported."""
    dataset: str
    epe: dict[str, float | None]


@dataclass(frozen=True, kw_only=True)
class ModelCard:
    name: str
    in_channels: int             # 3 (RGB) or 1 (gray)
    max_disparity: float         # px the graph's sigmoid 1.0 is scaled to
    max_disparity_certain: bool
    trained_on: str
    native_resolution: str       # "WxH"
    sha256: dict[str, str]       # artifact kind ("onnx", "pt", "int8") -> sha256 of the bundled file
    keras_file: str | None = None   # the published checkpoint's file name; None: trained by this project
    keras_sha256: str | None = None
    max_disparity_source: str = ""
    bf16_stages: tuple[Stage, ...] | None = None  # None: bf16 leaves the budget
    paper_speed: PaperSpeed | None = None
    table_ii: TableII | None = None
    int8: bool = field(init=False)  # whether an int8 artifact (<name>.int8.onnx) that keeps the budget is bundled

    def __post_init__(self) -> None:
        object.__setattr__(self, "int8", "int8" in self.sha256)  # read from the sha256 it lists, once


def _doubtful(name: str, trained_on: str, max_disparity: float, sha256: dict[str, str],
              table: TableII) -> ModelCard:
    """A SceneFlow checkpoint whose stored max disparity (the paper's) is doubtful; ``sha256`` holds the Keras
    file's under "keras"."""
    artifacts = {kind: digest for kind, digest in sha256.items() if kind != "keras"}
    return ModelCard(name=name, in_channels=3, max_disparity=max_disparity, max_disparity_certain=False,
                     trained_on=trained_on, native_resolution="960x540", sha256=artifacts,
                     keras_file=f"{name}.densemapnet.weights.h5", keras_sha256=sha256["keras"],
                     max_disparity_source=f"paper: max disparity {max_disparity:g} px; but samples with disparity "
                     "above the image width were removed before training, so the normalisation actually used may "
                     "have been smaller (doubtful)", table_ii=table)

CARDS: dict[str, ModelCard] = {card.name: card for card in (
    ModelCard(
        name="driving", in_channels=3, max_disparity=355.0, max_disparity_certain=True,
        trained_on="SceneFlow Driving", native_resolution="960x540",
        sha256={"onnx": "0ad71a167a334317b45f651084f653cc5edbc81650b3cd6732c409c2b2ac47d6",
                "pt": "5272e798edacb3dc70bed921aa658970607ac020983ea24d21a14884410d5c92"},
        keras_file="driving.densemapnet.weights.h5",
        keras_sha256="65b40c813d9eae79f9e7387f5ed80c15a9264e39f39cabce6280e779f6037062",
        max_disparity_source="paper: max disparity 355 px on Driving", bf16_stages=BF16_TAIL,
        paper_speed=PaperSpeed("960x540", 30.0, ">= 30 Hz at 960x540 (SceneFlow), GTX 1080Ti"),
        table_ii=TableII("driving", {"DenseMapNet": 6.56, "DispNet": 15.62, "SGM": 40.19, "MC-CNN-fast": 19.58})),
    _doubtful("flying", "SceneFlow FlyingThings3D (test subset)", 6772.0, {
        "onnx": "955e9835204462b88792840bbbd5039f733e92f9890735c768f4b2033cc72821",
        "pt": "a1287a40a59aa181bb02cd55fe310bf02690e84cf1989462baca3c2e68e18ad9",
        "keras": "91784166e824901cd05563ee1c35f5183864ef3aa61bd593869b3aaf6a05900b"},
        TableII("flyingthings3d", {"DenseMapNet": 5.07, "DispNet": 2.02, "SGM": 8.70, "MC-CNN-fast": 4.09})),
    _doubtful("monkaa", "SceneFlow Monkaa", 10500.0, {
        "onnx": "e6c3ec35cca80ca2a88f6805570510f73f27616f564a054a7d3f99080819645e",
        "pt": "0c0eeb7b45b87fbc8d73b5571c05a3f633cbece301c5c9634db07522581c144a",
        "keras": "5ddc2f39f3b5ba26a852cc1a26fcca82ecfe9a823928209401511e5ccb121580"},
        TableII("monkaa", {"DenseMapNet": 4.45, "DispNet": 5.99, "SGM": 20.16, "MC-CNN-fast": 6.71})),
    ModelCard(
        name="sintel", in_channels=3, max_disparity=255.0, max_disparity_certain=False, trained_on="MPI Sintel",
        native_resolution="1024x436",
        sha256={"onnx": "12b89b52ade7fe8312aa8431446f4d642d66bb8f298f28c1c9b405b824774c5f",
                "pt": "3ea9333d2537608543e5b76cc3b554b62609407d6643210a7a41da2599f63988",
                "int8": "f589e8eac152ca5717945994d74ce4e54ba4fb69815bf7b549621cfa9ead3968"},
        keras_file="mpi.densemapnet.weights.h5",
        keras_sha256="f8fe4b90c7c67ec813f99ec33a327a6e9a62f378d012d8adf90e33792c57c0d3",
        max_disparity_source="assumed: the paper does not state it; the training disparities were stored as 8-bit "
        "grayscale, so 255 is the largest value the normalisation can have used", bf16_stages=WHOLE_GRAPH,
        paper_speed=PaperSpeed("1024x436", 35.0, "35 Hz at 1024x436 (MPI Sintel), GTX 1080Ti"),
        table_ii=TableII("sintel", {"DenseMapNet": 4.41, "DispNet": 5.38, "SGM": 19.62, "MC-CNN-fast": 11.94})),
    ModelCard(
        name="kitti2015", in_channels=1, max_disparity=43887.0 / 256.0, max_disparity_certain=True,
        trained_on="KITTI 2015 (cropped 1224x200)", native_resolution="1224x200",
        sha256={"onnx": "e575552982c9a6f9e361c5473f62716ce0290da6c55bd17f8f1d3a2d1cf08e85",
                "pt": "cd0111f1fa9202a50db06207c08fb83bb84fc8caaf94dcaf8e05b991af29782d"},
        keras_file="kitti2015.densemapnet.weights.h5",
        keras_sha256="c02bd4417f7051b8ce25d7f379312837560b1524fe8b64d9217266d59efd5d92",
        max_disparity_source="paper: max disparity 43887/256 px (KITTI 16-bit PNG value 43887)",
        bf16_stages=BF16_TAIL,
        paper_speed=PaperSpeed("1224x200", 66.0, "66 Hz at 1224x200 (KITTI crop, gray), GTX 1080Ti"),
        table_ii=TableII("kitti2015", {"DenseMapNet": 2.52, "DispNet": 2.19, "SGM": 7.21, "MC-CNN-fast": None})),
    ModelCard(
        name="synthetic", in_channels=1, max_disparity=128.0, max_disparity_certain=True,
        trained_on="this project's procedural scenes (dmn-train --synthetic), from kitti2015",
        native_resolution="384x192 (training crops)",
        sha256={"onnx": "5aa5448ffd7c97923fb6150d67da3633a68f9da086d2dc2377927d49d3efd729",
                "pt": "14aba6577e89a2e7fb37f845a9937491fb9eea076b06b08d95b66b6011cf3f49"},
        max_disparity_source="dmn-train: the training targets were disparity / this value",
        bf16_stages=BF16_TAIL),
)}

BUNDLED = tuple(CARDS)
BUNDLED_INT8 = tuple(name for name, entry in CARDS.items() if entry.int8)
# The best bundled model on real scenes (docs/MODELS.md, *Accuracy*); every default reads this one name.
DEFAULT_MODEL = "kitti2015"


ARTIFACT_SUFFIXES = {"onnx": ".onnx", "int8": ".int8.onnx"}  # the runtime's artifacts; "pt" is dmn_export's


def card(name: str) -> ModelCard:
    """A bundled name -> its card; ModelError naming the bundled ones otherwise."""
    if name not in CARDS:
        raise ModelError(f"{one_line(name)}: no bundled model of that name (bundled: {', '.join(BUNDLED)})")
    return CARDS[name]


def bundled_file(name: str, kind: str = "onnx") -> Path:
    """A bundled name and artifact kind ("onnx", "int8") -> the file shipped in the package."""
    chosen = card(name)
    if kind not in ARTIFACT_SUFFIXES:
        raise ModelError(f"{one_line(kind)}: not an artifact the runtime ships (choose from "
                         f"{', '.join(ARTIFACT_SUFFIXES)})")
    if kind not in chosen.sha256:
        having = ", ".join(entry.name for entry in CARDS.values() if kind in entry.sha256) or "none"
        raise ModelError(f"{name}: no bundled {kind} model (bundled {kind}: {having}; the others leave the accuracy "
                         "budget); quantize one with dmn-quantize and pass its path")
    return _artifact(name, kind)


@dataclass(frozen=True, kw_only=True)
class ResolvedModel:
    """A model named once: the text given, its card where it is a bundled name (None: a file of its own), its fp32
    file, and its bundled int8 artifact where it has one; ``files``, made with the record, are both (a path: itself),
    every file a run may read, so that no output is written over a bundled model whatever the precision."""
    given: str
    card: ModelCard | None
    path: Path
    int8_path: Path | None = None
    files: tuple[Path, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "files", tuple(path for path in (self.path, self.int8_path) if path is not None))

    def file(self, precision: str) -> Path:
        """The file ``precision`` runs: a bundled name's int8 artifact for int8 (ModelError where there is none)."""
        if self.card is None or precision != "int8":
            return self.path
        return self.int8_path or bundled_file(self.card.name, "int8")

    def pinned(self, path: Path) -> bool:
        """Whether ``path`` (one of ``file``'s) holds the bytes this bundled name's card pins by sha256: an artifact
        whose graph and metadata the bundle wrote and checked, so a load checks neither again. False for a file of its own
        (no card) and for a bundled file whose bytes differ (it is probed like any other file)."""
        if self.card is None:
            return False
        return sha256_of(path) == self.card.sha256["int8" if path == self.int8_path else "onnx"]

    def check_file(self, option: str = "") -> None:
        """A path must be a regular file this process may read (a FIFO or device is named as such, never opened)
        whose name is UTF-8 (named with the ``option`` that gave it); ModelError where it is not there. A bundled
        name's files are the package's."""
        if self.card is not None:
            return
        if not self.path.exists():
            raise ModelError(f"{one_line(self.given)}: neither a bundled model ({', '.join(BUNDLED)}) nor an existing "
                             "file")
        check_readable_file(self.path, "model file", option=option)


def _artifact(name: str, kind: str) -> Path:
    return Path(str(resources.files("dmn_runtime") / "models" / f"{name}{ARTIFACT_SUFFIXES[kind]}"))


# Each bundled name, resolved once (at import): its card, its fp32 file and its int8 artifact where it has one.
RESOLVED = {name: ResolvedModel(given=name, card=entry, path=_artifact(name, "onnx"),
                                int8_path=_artifact(name, "int8") if entry.int8 else None)
            for name, entry in CARDS.items()}


def resolve(name_or_path: object) -> ResolvedModel:
    """A bundled name or a path to an .onnx file, as given -> ResolvedModel (a path's file is ``check_file``'s);
    ModelError for what is neither a str nor a path, and for an empty one (Path("") is the current folder)."""
    if not isinstance(name_or_path, (str, os.PathLike)):
        raise ModelError(f"a model is a bundled name ({', '.join(BUNDLED)}) or a path, got "
                         f"{type(name_or_path).__name__}")
    text = os.fspath(name_or_path)
    if isinstance(text, bytes) or not text:
        raise ModelError(f"a model is a bundled name ({', '.join(BUNDLED)}) or a path, got {text!r}")
    return RESOLVED[text] if text in RESOLVED else ResolvedModel(given=text, card=None, path=Path(text))


def resolve_model(name_or_path: str | Path, *, precision: str = "fp32") -> Path:
    """A bundled name (its artifact for ``precision``: int8 has its own) or a path to an .onnx file -> its path
    (``resolve``, ``ResolvedModel.check_file``)."""
    model = resolve(name_or_path)
    model.check_file()
    return model.file(precision)


def model_inputs(option: str, name_or_path: str | Path, *, precision: str = "auto") -> tuple[Input, ...]:
    """A model as the path plan's inputs: its ``files`` (an empty one is refused: it is no folder the outputs lie
    in); for ``precision`` int8, ModelError for a bundled name without an int8 artifact."""
    model = resolve(name_or_path)
    if precision == "int8":
        model.file("int8")  # a bundled name without an int8 artifact: refused, naming those that have one
    return tuple(Input(option, path) for path in model.files)


def sample_file(name: str) -> Path:
    """A file of the bundled sample pair ("left.png", "right.png", "disparity.pfm")."""
    return Path(str(resources.files("dmn_runtime") / "samples" / name))


def card_for_keras_sha256(digest: str) -> ModelCard | None:
    """The card of the published Keras checkpoint with this sha256, if it is one."""
    return next((card for card in CARDS.values() if card.keras_sha256 == digest), None)

