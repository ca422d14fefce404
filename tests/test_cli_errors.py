"""What a user sees when a command goes wrong: one line naming the problem, nothing of the run lost or rewritten.
Each test here failed before its fix (issue: nothing a user runs is lost or mislabelled)."""
import logging
import pathlib

import pytest
import torch

from training.agents import shac
from training.common.checkpoint import CorruptFileError, _shorten, load_kind
from training.identification import sysid
from training.reporting import curves
from training.reporting.curves import read_scalar
from warp_cstr import __main__ as simulate

TINY = ["horizon=4", "iterations=3", "checkpoint_every=2", "critic_iterations=2", "critic_minibatches=2",
        "env.episode_length=6", "validation.every=0"]


@pytest.fixture
def tiny_run(init_model, tmp_path):
    """A finished 3-iteration SHAC run of 4 environments (checkpoint at 3) made through the command line."""
    shac.main(["--num-envs", "4", "--name", "r", *TINY, f"init_model={init_model}", f"out_dir={tmp_path}"])
    return tmp_path / "r"


def test_a_resume_refuses_what_the_checkpoint_cannot_follow_and_rewrites_nothing(tiny_run):
    config = (tiny_run / "config.yaml").read_text()
    with pytest.raises(SystemExit, match=r"cannot change num_envs \(4 -> 8\)"):
        shac.main(["--resume", str(tiny_run), "num_envs=8"])
    with pytest.raises(SystemExit, match=r"cannot change seed"):
        shac.main(["--resume", str(tiny_run), "--seed", "3"])
    with pytest.raises(SystemExit, match=r"iterations=2 is fewer than the 3 the run has done"):
        shac.main(["--resume", str(tiny_run), "iterations=2"])
    assert (tiny_run / "config.yaml").read_text() == config  # untouched by the refused resumes
    shac.main(["--resume", str(tiny_run), "iterations=4"])  # more iterations: allowed
    assert torch.load(tiny_run / "checkpoint.pt", weights_only=False)["iteration"] == 4
    assert "iterations: 4" in (tiny_run / "config.yaml").read_text()


def test_after_a_resume_every_step_is_logged_once(tiny_run, caplog):
    """The resume repeats nothing in TensorBoard and loses no step (purge from the checkpoint's next step)."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    ckpt = torch.load(tiny_run / "checkpoint.pt", weights_only=False)
    blob = torch.load(tiny_run / "checkpoint.prev.pt", weights_only=False)  # iteration 2: as if killed after 3
    torch.save(blob, tiny_run / "checkpoint.pt")
    assert ckpt["iteration"] == 3 and blob["iteration"] == 2
    shac.main(["--resume", str(tiny_run), "iterations=4"])
    with caplog.at_level(logging.WARNING, logger="tensorboard"):
        steps, _ = read_scalar(tiny_run, "charts/avg_reward")
        assert steps.tolist() == [1, 2, 3, 4]
        assert "out of order" not in caplog.text  # the purge is expected: read_scalar does not report it
        acc = EventAccumulator(str(tiny_run), size_guidance={"scalars": 0}).Reload()
        assert "out of order event.step" in caplog.text  # (what a plain reader says of it)
    assert sorted(e.step for e in acc.Scalars("charts/avg_reward")) == [1, 2, 3, 4]


def test_a_resumed_session_counts_its_own_iterations(tiny_run, capsys):
    capsys.readouterr()
    shac.main(["--resume", str(tiny_run), "iterations=5"])
    assert "done: 2 iterations in" in capsys.readouterr().out


def test_resume_of_a_missing_run_names_the_path_once(tmp_path):
    with pytest.raises(SystemExit) as e:
        shac.main(["--resume", str(tmp_path / "none")])
    assert str(e.value).count(str(tmp_path / "none")) == 1 and "runs/shac/" + str(tmp_path) not in str(e.value)


def test_a_failed_start_leaves_no_empty_run_folder(tmp_path):
    with pytest.raises(SystemExit, match="no Koopman-SI model"):
        shac.main(["--name", "x", f"out_dir={tmp_path}", f"init_model={tmp_path}/none.pt",
                   "make_sysid_if_missing=false"])
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("args, message", [
    (["--config", "BAD"], r"BAD: not valid YAML at line 2, column 1"),
    (["betas=[0.7"], r"override 'betas=\[0.7': not valid YAML"),
    (["env=3"], r"config.env: expected a mapping"),
    (["--num-envs", "4", "num_envs=abc"], r"--num-envs 4 and the override num_envs=abc both set num_envs"),
    # issue 42, 9: the value that is wrong, named (not every rule of the group)
    (["gamma=1.5"], r"^shac: config: gamma=1.5: need 0 < gamma <= 1$"),
    (["lam=-1", "actor_lr=0"], r"lam=-1.0: need 0 <= lam <= 1; actor_lr=0.0: need > 0$"),
    (["iteratons=3"], r"unknown key\(s\) iteratons \(did you mean iterations\?\)"),
])
def test_bad_configs_are_one_line(tmp_path, args, message):
    bad = tmp_path / "bad.yaml"
    bad.write_text("horizon: [1\n")
    args = [str(bad) if a == "BAD" else a for a in args]
    message = message.replace("BAD", str(bad).replace("\\", "\\\\"))
    with pytest.raises(SystemExit, match=message) as e:
        shac.main(args)
    assert "\n" not in str(e.value)


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_a_cuda_run_without_cuda_is_one_line(init_model, tmp_path):
    with pytest.raises(SystemExit, match="this torch sees no CUDA device"):
        shac.main(["--name", "c", f"out_dir={tmp_path}", f"init_model={init_model}", "env.device=cuda"])
    assert not (tmp_path / "c").exists()


@pytest.mark.parametrize("override, message", [("num_seeds=0", "num_seeds must be >= 1"),
                                               ("train.max_epochs=0", "train.max_epochs must be >= 1")])
def test_sysid_refuses_empty_trainings(override, message):
    with pytest.raises(SystemExit, match=message):
        sysid.main([override])


@pytest.mark.parametrize("flag", ["--hours", "--num-envs"])
def test_simulate_refuses_zero(flag, capsys):
    with pytest.raises(SystemExit) as e:
        simulate.main([flag, "0"])
    assert e.value.code == 2 and "must be >= 1, got 0" in capsys.readouterr().err


def test_plot_curves_names_a_missing_folder_and_writes_under_runs(tiny_run, tmp_path, monkeypatch):
    with pytest.raises(SystemExit, match=f"no run folder {tmp_path / 'none'}"):
        curves.main([str(tmp_path / "none")])
    monkeypatch.chdir(tmp_path)  # the default output is under runs/, never into the committed docs/figures/
    curves.main([str(tiny_run), "--smooth", "1"])
    assert (tmp_path / "runs" / "figures" / "learning_curve.png").is_file()


def test_corrupt_file_messages_keep_whole_words(tmp_path):
    torch_text = ("PytorchStreamReader failed reading zip archive: failed finding central directory (the file is "
                  "not a zip archive written by torch.save, or it was cut short while being written)")
    short = _shorten(torch_text)
    assert short.endswith(" ...") and torch_text.startswith(short[:-4]) and torch_text[len(short) - 4] == " "
    path = tmp_path / "x.pt"
    path.write_bytes(b"not a torch file " * 20)
    with pytest.raises(CorruptFileError, match=r"x.pt \(Koopman model, 340 bytes\) cannot be read"):
        load_kind(path, "koopman_model", "Koopman model")


def test_the_prices_a_run_started_on_are_recorded_and_a_resume_on_others_is_refused(tiny_run):
    config = (tiny_run / "config.yaml").read_text()
    assert "prices_used: synthetic(seed=0)" in config  # (the tests hide the price file)
    (tiny_run / "config.yaml").write_text(config.replace("prices_used: synthetic(seed=0)", "prices_used: sha256:ab"))
    with pytest.raises(SystemExit, match=r"started on prices sha256:ab, but prices=auto gives synthetic\(seed=0\)"):
        shac.main(["--resume", str(tiny_run), "iterations=4"])


def test_a_run_started_on_synthetic_prices_can_be_kept_on_them(tiny_run, price_file, monkeypatch):
    """Issue 42, 4: once the price file is found, the refusal says how to keep the run synthetic, and that works."""
    monkeypatch.setenv("WARP_CSTR_PRICE_FILE", str(price_file))
    with pytest.raises(SystemExit, match=r"started on prices synthetic\(seed=0\).*with the override prices=synthetic"):
        shac.main(["--resume", str(tiny_run), "iterations=4"])
    shac.main(["--resume", str(tiny_run), "iterations=4", "prices=synthetic"])
    assert torch.load(tiny_run / "checkpoint.pt", weights_only=False)["iteration"] == 4


def test_flags_and_overrides_mix_in_any_order(init_model, tmp_path):
    """Issue 42, 7: `--num-envs 4 horizon=4 --name x iterations=1` (argparse's intermixed parsing)."""
    shac.main(["--num-envs", "4", *TINY[:1], "--name", "x", "iterations=1", *TINY[2:], f"init_model={init_model}",
               "--seed", "1", f"out_dir={tmp_path}"])
    assert torch.load(tmp_path / "x" / "checkpoint.pt", weights_only=False)["iteration"] == 1


def test_the_simulators_help_names_itself_and_cites_no_private_path():
    """Issue 42, 9: `warp-cstr-simulate --help` shows its own name; no help cites ../shared (users have none)."""
    import shutil
    import subprocess
    import sys

    module = subprocess.run([sys.executable, "-m", "warp_cstr", "--help"], capture_output=True, text=True)
    assert module.returncode == 0 and module.stdout.startswith("usage: python -m warp_cstr")
    assert "shared" not in module.stdout
    script = shutil.which("warp-cstr-simulate", path=str(pathlib.Path(sys.executable).parent))
    if script is None:
        pytest.skip("the console scripts are not installed (pip install -e .)")
    own = subprocess.run([script, "--help"], capture_output=True, text=True)
    assert own.returncode == 0 and own.stdout.startswith("usage: warp-cstr-simulate"), own.stdout[:200]
