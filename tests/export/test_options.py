"""What a resumable run's state folder allows: one live run, and the temporaries a killed run left removed."""
import pytest

from dmn_export.errors import TrainingError
from dmn_export.options import hold_state


def test_holding_the_state_removes_a_killed_runs_temporaries_of_it_only(tmp_path):
    """A SIGKILL while the state was written left .state.<hex>.pt there for ever (D8)."""
    state = tmp_path / "state.pt"
    kept = {"state.pt": b"saved", ".state.a5256ba.pt": b"7 hex digits: not ours", "notes.txt": b"the user's",
            ".log.a5256bab.csv": b"another file's", ".state.a5256bab.pt.kept": b"a second name"}
    for name, data in {**kept, ".state.a5256bab.pt": b"half", ".state.0123cdef.pt": b"half"}.items():
        (tmp_path / name).write_bytes(data)
    with hold_state(state):
        assert {path.name: path.read_bytes() for path in tmp_path.iterdir()} == kept


def test_a_second_live_run_on_one_state_folder_is_refused_and_leaves_the_first_runs_temporary(tmp_path):
    state = tmp_path / "state.pt"
    with hold_state(state):
        (tmp_path / ".state.0123cdef.pt").write_bytes(b"being written by the live run")
        with pytest.raises(TrainingError) as refused:
            with hold_state(state):
                pass
        assert str(refused.value) == (f"{tmp_path}: another run is using this state folder now (wait for it, or give "
                                      "another --state-dir)")
        assert (tmp_path / ".state.0123cdef.pt").read_bytes() == b"being written by the live run"
    with hold_state(state):  # released at the end of the first
        assert not (tmp_path / ".state.0123cdef.pt").exists()
