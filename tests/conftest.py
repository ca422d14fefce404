import os
import pathlib
import signal
import subprocess
import time

import pytest

from warp_cstr.prices import DEFAULT_PRICE_FILE

ROOT = pathlib.Path(__file__).resolve().parents[1]
# $WARP_CSTR_PRICE_FILE, else ../shared/data/ (the package's own lookup, so that tests and runs agree); "none"
# (CI's second pass) hides it
PRICE_FILE = pathlib.Path(os.environ.get("WARP_CSTR_PRICE_FILE") or DEFAULT_PRICE_FILE)


@pytest.fixture(autouse=True, scope="session")
def no_price_file_lookup():
    """Code that looks for the price file by itself (`prices=auto`), in the tests' process or in the processes they
    start, finds none, so that no test's data depends on which files the machine has: tests that need the real
    prices take `price_file` and pass its path. (Session scope: it must hold before any module fixture runs.)"""
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("WARP_CSTR_PRICE_FILE", "none")
        yield


@pytest.fixture(scope="session")
def price_file() -> pathlib.Path:
    if not PRICE_FILE.is_file():
        pytest.skip(f"real price data not found at {PRICE_FILE} (set WARP_CSTR_PRICE_FILE to its path)")
    return PRICE_FILE


def quiet(*_):
    """A log function that prints nothing."""


@pytest.fixture(scope="session")
def tiny_si_model():
    return make_tiny_si_model()


def make_tiny_si_model():
    """A Koopman model fitted briefly to a small SI data set (realistic dynamics, seconds to make)."""
    from training.identification.data import DataConfig, generate
    from training.identification.sysid import SysIdConfig, train_seed
    from warp_cstr import load_config

    # the first version's data scheme, fixed here: the tests' QP instances and tolerances were chosen on this model
    data = generate(DataConfig(num_trajectories=12, hours=24, num_train=9, seed=1, controls="uniform", restart=False))
    cfg = load_config(SysIdConfig, None, ["train.max_epochs=20", "train.patience=20", "train.lr=3e-3",
                                          "loss.rollout_steps=8"])
    m, _ = train_seed(cfg, data, seed=0, log=lambda *_: None)
    for p in m.parameters():
        p.requires_grad_(False)
    return m


@pytest.fixture(scope="module")
def init_model(tiny_si_model, tmp_path_factory):
    """tiny_si_model saved to a file, as the trainers' init_model."""
    path = tmp_path_factory.mktemp("si") / "model.pt"
    tiny_si_model.save(path)
    return path


def die_with_parent() -> None:
    """preexec_fn of the tests' long subprocesses (sweeps and their local Ray, commands sent SIGINT): the child gets
    SIGKILL when the pytest process dies, however it dies, so that a killed test run leaves no sweep.py behind
    (its Ray processes share the driver's fate). Linux only; elsewhere nothing is set."""
    import ctypes
    import signal
    import sys

    if sys.platform.startswith("linux"):
        PR_SET_PDEATHSIG = 1
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


def window_gradient_check(trainer, eps: float, seed: int = 3) -> tuple[float, float]:
    """(analytic, numeric): d(actor loss of one SHAC window)/d(actor parameters) along a random direction, by
    autograd and by central differences of the same window (the trainer's state, with its start states and
    exploration noise, restored before each rollout)."""
    import copy

    import torch
    snapshot = copy.deepcopy(trainer.state_dict())
    params = list(trainer.model.parameters())
    g = torch.Generator().manual_seed(seed)
    direction = [torch.randn(p.shape, generator=g, dtype=p.dtype) for p in params]

    def window_loss():
        trainer.load_state_dict(copy.deepcopy(snapshot) | {"model": trainer.model.state_dict()})
        loss, _ = trainer.rollout(dict.fromkeys(("qp_forward", "simulation"), 0.0))
        return loss

    grads = torch.autograd.grad(window_loss(), params)
    analytic = float(sum((gr * d).sum() for gr, d in zip(grads, direction)))
    base = [p.detach().clone() for p in params]
    values = []
    for sign in (1, -1):
        with torch.no_grad():
            for p, b, d in zip(params, base, direction):
                p.copy_(b + sign * eps * d)
        values.append(float(window_loss().detach()))
    return analytic, (values[0] - values[1]) / (2 * eps)


def _as_from_a_terminal() -> None:
    """preexec_fn of interrupt_when: SIGINT back to its default, as a command started at a terminal has it. A test
    run started in the background from a script (`nohup bash .ci/run &`) inherits SIGINT ignored, and Python then
    installs no KeyboardInterrupt handler, so the Ctrl-C tests would test the launcher, not the command."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)
    die_with_parent()


def interrupt_when(cmd, ready: str, timeout: float = 120.0, after: float = 0.5, sig=signal.SIGINT):
    """Start `cmd`, wait until its output shows `ready`, send `sig` (SIGINT), and return (exit code, output after
    it)."""
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen(cmd, preexec_fn=_as_from_a_terminal, cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True, env=env)
    seen, t0 = [], time.monotonic()
    try:
        for line in proc.stdout:
            seen.append(line)
            if ready in line:
                break
            assert time.monotonic() - t0 < timeout, "".join(seen)
        else:
            pytest.fail(f"the command ended before {ready!r}:\n{''.join(seen)}")
        time.sleep(after)  # inside the work (an IPOPT solve, a training epoch)
        proc.send_signal(sig)
        rest = proc.stdout.read()
        return proc.wait(timeout=60), rest
    finally:
        if proc.poll() is None:
            proc.kill()
