"""Learning curves of several runs: mean and standard deviation over the runs (seeds) of a TensorBoard scalar.

    python training/plot_curves.py runs/shac/default_seed* [--tag charts/avg_reward] [--smooth 10]
                                   [--out docs/figures/shac_learning_curve.png]
    python training/plot_curves.py runs/ppo/default_seed* --steps-per-update 2048 --title PPO \
        --reference docs/figures/shac_learning_curve.json --reference-label SHAC --out docs/figures/ppo_vs_shac.png

Also writes the curves as JSON beside the PNG. --steps-per-update converts SB3's x axis (environment steps) to
updates; --reference overlays a curve written before (its JSON).
"""
from __future__ import annotations

import argparse
import json
import logging
import pathlib
import sys

import numpy as np


def read_scalar(run_dir: pathlib.Path, tag: str) -> tuple[np.ndarray, np.ndarray]:
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # (slow to import)
    from tensorboard.util import tb_logging

    # a resumed run's writer purges the steps logged after its checkpoint, which the reader reports as "out of
    # order event.step ... a TensorFlow restart": expected here, so not shown
    tb_logger = tb_logging.get_logger()
    level = tb_logger.level
    tb_logger.setLevel(logging.ERROR)
    try:
        acc = EventAccumulator(str(run_dir), size_guidance={"scalars": 0}).Reload()
    finally:
        tb_logger.setLevel(level)
    if tag not in acc.Tags()["scalars"]:
        raise SystemExit(f"plot_curves: {run_dir} has no scalar {tag!r} (has {', '.join(acc.Tags()['scalars'])})")
    events = {e.step: e.value for e in acc.Scalars(tag)}  # a resumed run rewrites steps: keep the last value
    steps = np.array(sorted(events))
    return steps, np.array([events[s] for s in steps])


def smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1:
        return y
    kernel = np.ones(window) / window
    padded = np.concatenate([np.full(window - 1, y[0]), y])
    return np.convolve(padded, kernel, mode="valid")


def plot_mean_std(out: pathlib.Path, curves: list[tuple[np.ndarray, np.ndarray]], title: str, ylabel: str,
                  smooth_window: int = 10, reference: dict | None = None, reference_label: str = "reference",
                  xlabel: str = "update (one actor update; 2048 environment hours each by default)") -> dict:
    """Mean +- std over runs of curves [(steps, values)] (cut to the shortest), as a PNG and its JSON beside it;
    returns the JSON's content."""
    n = min(len(s) for s, _ in curves)
    steps = curves[0][0][:n]
    ys = np.stack([smooth(np.asarray(y[:n], float), smooth_window) for _, y in curves])
    mean, std = ys.mean(0), ys.std(0)

    import matplotlib  # (lazy: slow to import, and only the figures need it)
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 3.6))
    ax.plot(steps, mean, color="C0", label=f"{title}: mean over {len(curves)} run(s)")
    ax.fill_between(steps, mean - std, mean + std, color="C0", alpha=0.25, label="+- 1 std")
    if reference is not None:
        r_mean, r_std = np.array(reference["mean"]), np.array(reference["std"])
        ax.plot(reference["steps"], r_mean, color="C1",
                label=f"{reference_label}: mean over {len(reference['runs'])} run(s)")
        ax.fill_between(reference["steps"], r_mean - r_std, r_mean + r_std, color="C1", alpha=0.25)
    ax.set_xlabel(xlabel)
    ax.set_ylabel(f"{ylabel} (moving average {smooth_window})")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=150)
    plt.close(fig)
    return {"smooth": smooth_window, "steps": np.asarray(steps).tolist(), "mean": mean.tolist(), "std": std.tolist()}


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("runs", nargs="+", type=pathlib.Path)
    p.add_argument("--tag", default="charts/avg_reward")
    p.add_argument("--smooth", type=int, default=10, help="moving-average window in iterations")
    p.add_argument("--out", type=pathlib.Path, default=pathlib.Path("runs/figures/learning_curve.png"))
    p.add_argument("--title", default="SHAC, Koopman-eNMPC policy")
    p.add_argument("--steps-per-update", type=int, default=1, help="divide the logged steps by this (PPO: 2048)")
    p.add_argument("--reference", type=pathlib.Path, default=None, help="a curve's JSON to overlay")
    p.add_argument("--reference-label", default="reference")
    a = p.parse_intermixed_args(argv)
    missing = [str(r) for r in a.runs if not r.is_dir()]
    if missing:
        sys.exit(f"plot_curves: no run folder {', '.join(missing)}")
    curves = [(s / a.steps_per_update, y) for s, y in (read_scalar(r, a.tag) for r in a.runs)]
    a.out.parent.mkdir(parents=True, exist_ok=True)
    reference = json.loads(a.reference.read_text()) if a.reference is not None else None
    blob = plot_mean_std(a.out, curves, a.title, a.tag, a.smooth, reference, a.reference_label)
    a.out.with_suffix(".json").write_text(json.dumps({"tag": a.tag, "runs": [str(r) for r in a.runs], **blob}))
    print(f"wrote {a.out} ({len(curves)} runs, {len(blob['steps'])} iterations)")


if __name__ == "__main__":
    main()
