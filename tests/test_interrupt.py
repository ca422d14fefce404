"""Ctrl-C stops a command with one line and leaves no result behind (issue 42, point 1). Each test sends SIGINT
to a real subprocess once it is well into its work."""
import signal
import sys
import time

import pytest
from conftest import interrupt_when


def test_ctrl_c_stops_an_nmpc_evaluation_and_writes_no_metrics(tmp_path):
    """IPOPT must not turn the interrupt into a failed solve and the run go on to write metrics.json."""
    out = tmp_path / "n"
    code, rest = interrupt_when([sys.executable, "training/evaluate.py", "--controller", "nmpc", "--window",
                                 "2018-03-26..2018-03-31", "--out", str(out)], "evaluate nmpc:")
    assert code == 130, rest
    assert rest.strip().splitlines()[-1] == "evaluate: interrupted; nothing was written", rest
    assert "Traceback" not in rest and "Exception" not in rest and len(rest.strip().splitlines()) <= 2, rest
    assert not (out / "metrics.json").exists()


@pytest.mark.parametrize("sig, code_expected, word", [(signal.SIGINT, 130, "interrupted"),
                                                       (signal.SIGTERM, 143, "terminated")])
def test_ctrl_c_or_kill_in_sysid_is_one_line(tmp_path, sig, code_expected, word):
    """SIGTERM too (`kill PID`: a background job started from a script has SIGINT ignored)."""
    code, rest = interrupt_when([sys.executable, "training/sysid.py", "num_seeds=1", "name=i",
                                 f"out_dir={tmp_path}", "data.num_trajectories=8", "data.hours=24",
                                 "data.num_train=6", "train.max_epochs=100000",
                                 "train.patience=100000"], "epoch", after=1.0, sig=sig)
    assert code == code_expected, rest
    assert rest.strip().splitlines()[-1] == f"sysid: {word}; no new model was written", rest
    assert "Traceback" not in rest, rest
    assert not (tmp_path / "i" / "model.pt").exists()


def test_kill_during_an_nmpc_solve_is_delivered_after_it(tmp_path):
    """A SIGTERM inside IPOPT is held back like Ctrl-C, then stops the evaluation cleanly (status 143)."""
    out = tmp_path / "n"
    code, rest = interrupt_when([sys.executable, "training/evaluate.py", "--controller", "nmpc", "--window",
                                 "2018-03-26..2018-03-31", "--out", str(out)], "evaluate nmpc:", sig=signal.SIGTERM)
    assert code == 143, rest
    assert rest.strip().splitlines()[-1] == "evaluate: terminated; nothing was written", rest
    assert "Traceback" not in rest, rest
    assert not (out / "metrics.json").exists()


def test_sigterm_as_interrupt_raises_inside_and_restores_the_handler_after():
    """What the sweep wraps its runs in (and exit_on_interrupt every command): a SIGTERM becomes Terminated, a
    KeyboardInterrupt, inside the block only."""
    from warp_cstr.interrupt import Terminated, sigterm_as_interrupt

    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(Terminated), sigterm_as_interrupt():
        signal.raise_signal(signal.SIGTERM)
        time.sleep(1)  # (the handler runs before this returns)
    assert signal.getsignal(signal.SIGTERM) is before
    assert issubclass(Terminated, KeyboardInterrupt)
