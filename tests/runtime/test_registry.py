import dataclasses
import hashlib
import os
import re
from fractions import Fraction
from pathlib import Path

import onnxruntime
import pytest

from dmn_runtime.contract import ModelMetadata
from dmn_runtime.errors import InputError, ModelError, OutputError
from dmn_runtime.registry import (BUNDLED, CARDS, DEFAULT_MODEL, RESOLVED, bundled_file, card, model_inputs, resolve,
                                  resolve_model)
from dmn_runtime.validation.paths import Input, Output, check_paths

ROOT = Path(__file__).resolve().parents[2]
MODELS_PAGE = ROOT / "docs" / "MODELS.md"  # the bundled models as users read them
PT_DIR = ROOT / "export" / "models"  # dmn_export's artifacts, beside the runtime in the source tree
ARTIFACTS = [(name, kind) for name, entry in CARDS.items() for kind in entry.sha256]
PUBLISHED = [name for name, entry in CARDS.items() if entry.keras_file]


def artifact(name: str, kind: str) -> Path:
    if kind == "pt":
        path = PT_DIR / f"{name}.pt"
        if not path.is_file():
            pytest.skip(f"{path} is not here (an installed runtime without the source tree)")
        return path
    return bundled_file(name, kind)


def stored_metadata(path: Path) -> ModelMetadata:
    """The metadata an .onnx file carries, read by ONNX Runtime (no onnx package needed)."""
    return ModelMetadata.from_properties(onnxruntime.InferenceSession(
        str(path), providers=["CPUExecutionProvider"]).get_modelmeta().custom_metadata_map, str(path))


@pytest.mark.parametrize("name, kind", ARTIFACTS)
def test_every_bundled_artifact_has_the_sha256_of_its_card(name, kind):
    assert hashlib.sha256(artifact(name, kind).read_bytes()).hexdigest() == CARDS[name].sha256[kind]


@pytest.mark.parametrize("name, kind", [(name, kind) for name, kind in ARTIFACTS if kind != "pt"])
def test_every_bundled_artifact_is_pinned_by_its_cards_sha256(name, kind):
    assert RESOLVED[name].pinned(RESOLVED[name].file("int8" if kind == "int8" else "fp32"))


@pytest.mark.parametrize("edit", [b"", b"\0"])
def test_a_file_of_its_own_or_a_bundled_name_of_other_bytes_is_not_pinned(tmp_path, edit):
    copy = tmp_path / "kitti2015.onnx"
    copy.write_bytes(bundled_file("kitti2015").read_bytes() + edit)
    assert not resolve(copy).pinned(copy)  # no card, whatever its bytes
    # the card's bytes are pinned wherever they lie; one byte more is not
    assert dataclasses.replace(RESOLVED["kitti2015"], path=copy).pinned(copy) is (edit == b"")


@pytest.mark.parametrize("name, kind", [(name, kind) for name, kind in ARTIFACTS if kind != "pt"])
def test_every_bundled_model_carries_the_facts_of_its_card(name, kind):
    entry, meta = CARDS[name], stored_metadata(bundled_file(name, kind))
    assert (meta.name, meta.in_channels, meta.max_disparity, meta.max_disparity_certain,
            meta.max_disparity_source) == (name, entry.in_channels, entry.max_disparity,
                                           entry.max_disparity_certain, entry.max_disparity_source)
    # An int8 artifact is quantized whole; bf16 stages describe the fp32 graph.
    assert (meta.precision, meta.stages("bf16")) == (("int8", None) if kind == "int8" else (None, entry.bf16_stages))


@pytest.mark.parametrize("name", PUBLISHED)
def test_every_published_model_names_its_keras_source_and_dataset(name):
    entry, meta = CARDS[name], stored_metadata(bundled_file(name))
    assert (meta.trained_on, meta.native_resolution, meta.source_file, meta.source_sha256) == (
        entry.trained_on, entry.native_resolution, entry.keras_file, entry.keras_sha256)


def documented_models() -> dict[str, tuple[int, float]]:
    """docs/MODELS.md's "Bundled models" table: name -> (input channels, max disparity in px)."""
    section = MODELS_PAGE.read_text(encoding="utf-8").split("## Bundled models", 1)[1].split("\n#", 1)[0]
    rows = [line for line in section.splitlines() if line.startswith("| `")]
    models = {}
    for row in rows:
        name, _, channels, max_disparity = (cell.strip() for cell in row.strip("|").split("|")[:4])
        exact = max_disparity.split("=")[0].strip()  # "43887/256 = 171.43": the exact value is the fraction
        models[re.match(r"`([^`]+)`", name).group(1)] = ({"RGB": 3, "gray": 1}[channels], float(Fraction(exact)))
    return models


def test_the_models_page_lists_exactly_the_bundled_models_with_their_channels_and_max_disparity():
    assert documented_models() == {name: (entry.in_channels, entry.max_disparity) for name, entry in CARDS.items()}


def test_the_models_page_marks_the_default_model_and_only_it():
    section = MODELS_PAGE.read_text(encoding="utf-8").split("## Bundled models", 1)[1].split("\n#", 1)[0]
    assert [line.split("|")[1].strip() for line in section.splitlines() if "(default)" in line] == [
        f"`{DEFAULT_MODEL}` (default)"] and DEFAULT_MODEL in BUNDLED


def test_the_readme_names_the_default_model():
    assert f"The default is `{DEFAULT_MODEL}`" in (ROOT / "README.md").read_text(encoding="utf-8")


@pytest.mark.parametrize("name, kind, message", [
    ("kitti2012", "onnx", "kitti2012: no bundled model of that name (bundled: driving, flying, monkaa, sintel, "
                          "kitti2015, synthetic)"),
    ("kitti\n2012", "onnx", "kitti\\n2012: no bundled model of that name (bundled: driving, flying, monkaa, sintel, "
                            "kitti2015, synthetic)"),
    ("driving", "int8", "driving: no bundled int8 model (bundled int8: sintel; the others leave the accuracy "
                        "budget); quantize one with dmn-quantize and pass its path"),
    ("driving", "pt", "pt: not an artifact the runtime ships (choose from onnx, int8)"),
    ("driving", "int8\x1b", "int8\\x1b: not an artifact the runtime ships (choose from onnx, int8)"),
])
def test_a_name_or_kind_that_is_not_bundled_is_refused_in_one_line(name, kind, message):
    with pytest.raises(ModelError) as error:
        bundled_file(name, kind)
    assert str(error.value) == message


def test_a_card_is_found_by_its_name():
    assert card("sintel") is CARDS["sintel"]


def special_file(tmp_path: Path, kind: str) -> Path:
    """A path of ``kind``: a FIFO, a folder or a device, none of them a model file."""
    if kind == "device":
        return Path("/dev/null")
    path = tmp_path / f"{kind}.onnx"
    os.mkfifo(path) if kind == "fifo" else path.mkdir()
    return path


@pytest.mark.parametrize("kind, message", [
    ("fifo", "{path}: is a FIFO, not a regular file"),
    ("folder", "{path}: is a folder, not a regular file"),
    ("device", "{path}: is a device, not a regular file"),
])
def test_a_model_path_that_is_no_regular_file_is_named_as_such_before_it_is_opened(tmp_path, kind, message):
    path = special_file(tmp_path, kind)
    with pytest.raises(InputError) as error:
        resolve_model(path)
    assert str(error.value) == message.format(path=path)


def test_a_missing_model_path_is_neither_bundled_nor_a_file(tmp_path):
    with pytest.raises(ModelError) as error:
        resolve_model(tmp_path / "none.onnx")
    assert str(error.value) == (f"{tmp_path / 'none.onnx'}: neither a bundled model (driving, flying, monkaa, "
                                "sintel, kitti2015, synthetic) nor an existing file")


@pytest.mark.parametrize("function", [resolve_model, lambda model: model_inputs("--model", model)])
@pytest.mark.parametrize("model, got", [("", "''"), (None, "NoneType"), (3, "int"), (b"driving", "bytes")])
def test_an_empty_or_untyped_model_is_named_as_such_not_as_a_folder(function, model, got):
    with pytest.raises(ModelError) as error:
        function(model)
    assert str(error.value) == ("a model is a bundled name (driving, flying, monkaa, sintel, kitti2015, synthetic) or "
                                f"a path, got {got}")


@pytest.mark.parametrize("model, precision, files", [
    ("kitti2015", "fp32", [("kitti2015", "onnx")]),
    ("driving", "bf16", [("driving", "onnx")]),
    ("sintel", "int8", [("sintel", "onnx"), ("sintel", "int8")]),
    ("sintel", "fp32", [("sintel", "onnx"), ("sintel", "int8")]),
    ("my.onnx", "int8", ["my.onnx"]),
])
def test_a_model_enters_the_path_plan_as_every_file_it_has(model, precision, files):
    expected = [Input("--model", Path(entry) if isinstance(entry, str) else bundled_file(*entry)) for entry in files]
    assert list(model_inputs("--model", model, precision=precision)) == expected


def test_int8_of_a_bundled_name_without_an_int8_artifact_is_refused_in_the_path_plan():
    with pytest.raises(ModelError) as error:
        model_inputs("--model", "driving", precision="int8")
    assert str(error.value).startswith("driving: no bundled int8 model (bundled int8: sintel;")


def test_an_output_onto_a_bundled_model_named_by_name_is_refused():
    model = bundled_file("kitti2015")
    with pytest.raises(OutputError) as error:
        check_paths(model_inputs("--model", "kitti2015"), [Output("--json", model)])
    assert str(error.value) == f"{model} (--json): is the input {model} (--model); it would be overwritten"
