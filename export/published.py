"""What is known about the five published Keras checkpoints, keyed by the SHA-256 of the file.

This is the only place these facts are written down; conversion copies them into the ``.pt`` and the
``.onnx`` metadata, and everything downstream reads them from the artifact.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PublishedCheckpoint:
    name: str                 # the project's name for the model
    source_file: str          # file name as published
    trained_on: str
    native_resolution: str    # "WxH"
    max_disparity: float      # px; network output x this = disparity in px
    max_disparity_source: str
    max_disparity_certain: bool


PUBLISHED: dict[str, PublishedCheckpoint] = {
    "65b40c813d9eae79f9e7387f5ed80c15a9264e39f39cabce6280e779f6037062": PublishedCheckpoint(
        "driving", "driving.densemapnet.weights.h5", "SceneFlow Driving", "960x540", 355.0,
        "paper: max disparity 355 px on Driving", True),
    "91784166e824901cd05563ee1c35f5183864ef3aa61bd593869b3aaf6a05900b": PublishedCheckpoint(
        "flying", "flying.densemapnet.weights.h5", "SceneFlow FlyingThings3D (test subset)", "960x540", 6772.0,
        "paper: max disparity 6772 px; but samples with disparity above the image width were removed "
        "before training, so the normalisation actually used may have been smaller (doubtful)", False),
    "5ddc2f39f3b5ba26a852cc1a26fcca82ecfe9a823928209401511e5ccb121580": PublishedCheckpoint(
        "monkaa", "monkaa.densemapnet.weights.h5", "SceneFlow Monkaa", "960x540", 10500.0,
        "paper: max disparity 10500 px; but samples with disparity above the image width were removed "
        "before training, so the normalisation actually used may have been smaller (doubtful)", False),
    "f8fe4b90c7c67ec813f99ec33a327a6e9a62f378d012d8adf90e33792c57c0d3": PublishedCheckpoint(
        "sintel", "mpi.densemapnet.weights.h5", "MPI Sintel", "1024x436", 255.0,
        "assumed: the paper does not state it; the training disparities were stored as 8-bit grayscale, "
        "so 255 is the largest value the normalisation can have used", False),
    "c02bd4417f7051b8ce25d7f379312837560b1524fe8b64d9217266d59efd5d92": PublishedCheckpoint(
        "kitti2015", "kitti2015.densemapnet.weights.h5", "KITTI 2015 (cropped 1224x200)", "1224x200",
        43887.0 / 256.0, "paper: max disparity 43887/256 px (KITTI 16-bit PNG value 43887)", True),
}

