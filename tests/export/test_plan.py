import pytest

from dmn_export.plan import plan_static
from dmn_runtime.errors import InputError
from dmn_runtime.validation import memory


@pytest.mark.parametrize("size, batch, shape", [(None, None, None), ("64x32", None, (1, 32, 64)),
                                                ("64x32", 3, (3, 32, 64)), ("64x32", 3.0, (3, 32, 64))])
def test_static_and_batch_plan_the_shape_of_the_export(size, batch, shape):
    assert plan_static(size, batch) == shape


@pytest.mark.parametrize("batch, message", [(0, "--batch must be >= 1 and <= 256, got 0"),
                                            (257, "--batch must be >= 1 and <= 256, got 257"),
                                            (1.5, "--batch must be a whole number, got 1.5")])
def test_a_static_batch_out_of_bounds_is_refused(batch, message):
    with pytest.raises(InputError) as error:
        plan_static("64x32", batch)
    assert str(error.value) == message


def test_a_static_size_that_does_not_fit_in_memory_is_refused(monkeypatch):
    monkeypatch.setattr(memory, "available_memory", lambda: 2 ** 30)
    with pytest.raises(InputError) as error:
        plan_static("4096x4096")
    assert str(error.value) == ("4096x4096 needs about 6.2 GiB for inference, more than the 1.0 GiB available; the "
                                "export runs the network at its static size; choose a smaller --static or --batch")
