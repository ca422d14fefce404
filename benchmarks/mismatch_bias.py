"""How the one-hour prediction error of a Koopman controller's model depends on the move, on mismatched plants
(docs/robustness.md, "Not done yet"): a measurement of the model's error, not of speed.

    python benchmarks/mismatch_bias.py [--checkpoint results/table1/shac_seed0/selected.pt]
        [--window 2017-10-02..2017-10-29] [--json runs/bench/mismatch_bias.json]

The controller (SHAC's margins, exact penalty, offset-free gain 0.02) runs one episode over the window on the
nominal plant and at k -5 %, +5 %, +10 %, all in one batch. Each hour, the model's prediction of the measured
scaled c (from the last measurement and the applied move, as the offset-free estimator makes it) is compared with
the measurement, and the error is fitted by least squares with a constant, a constant and the move, a constant and
the last state, and all three. The rms residual says how much of the error each regressor explains; a move-dependent
disturbance d = d_0 + D u would help against a mismatch only where the move explains more than on the nominal plant.
"""
from __future__ import annotations

import argparse
import json
import pathlib

import numpy as np
import torch

from training.evaluation.evaluate import make_controller
from warp_cstr import CSTREnv, EnvConfig
from warp_cstr.prices import resolve_prices

PLANTS = {"nominal": {}, "k-5%": {"k": 0.95}, "k+5%": {"k": 1.05}, "k+10%": {"k": 1.10}}
MPC = {"backoff_c": 0.05, "backoff_S": 0.05, "backend": "warp", "offset_free": True, "offset_free_gain": 0.02}


def errors(checkpoint: str, window: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(e, u, x): the one-hour prediction error of the scaled (c, T) [H, N, 2], the move before it and the state it
    was predicted from, for the plants of PLANTS."""
    prices = resolve_prices("auto", window)
    env = CSTREnv(len(PLANTS), prices, EnvConfig(), mode="test", seed=1, plant_factors=list(PLANTS.values()),
                  measurement_noises=[0.0] * len(PLANTS))
    policy = make_controller("shac", checkpoint, env.dtype, "exact", MPC)[0].policy
    obs = env.observation()
    e, u, x = [], [], []
    last = None
    for _ in range(env.episode_length):
        prediction = policy.offset.prediction  # the model's prediction of this measurement (None at first)
        if prediction is not None:
            e.append((obs[:, :2] - prediction).numpy())
            u.append(last[0])
            x.append(last[1])
        with torch.no_grad():
            move, _ = policy(obs)
        last = (move.numpy().copy(), obs[:, :2].numpy().copy())
        obs, *_ = env.step(move)
    return np.array(e), np.array(u), np.array(x)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--checkpoint", default="results/table1/shac_seed0/selected.pt")
    p.add_argument("--window", default="2017-10-02..2017-10-29", help="training prices only")
    p.add_argument("--json", type=pathlib.Path, default=pathlib.Path("runs/bench/mismatch_bias.json"))
    a = p.parse_intermixed_args()
    torch.set_num_threads(1)
    e, u, x = errors(a.checkpoint, a.window)
    rows = []
    print("| plant | rms error of c | around its mean | with the move | with the state | with both |")
    print("|---|---|---|---|---|---|")
    for i, plant in enumerate(PLANTS):
        err, ones = e[:, i, 0], np.ones((len(e), 1))
        rms = {}
        for name, reg in (("constant", ones), ("move", np.c_[ones, u[:, i]]), ("state", np.c_[ones, x[:, i]]),
                          ("both", np.c_[ones, u[:, i], x[:, i]])):
            coef, *_ = np.linalg.lstsq(reg, err, rcond=None)
            rms[name] = float(np.sqrt(np.mean((err - reg @ coef) ** 2)))
        rows.append({"plant": plant, "rms": float(np.sqrt(np.mean(err ** 2))), "rms_residual": rms})
        print(f"| {plant} | {rows[-1]['rms']:.3f} | {rms['constant']:.3f} | {rms['move']:.3f} | {rms['state']:.3f} "
              f"| {rms['both']:.3f} |")
    a.json.parent.mkdir(parents=True, exist_ok=True)
    a.json.write_text(json.dumps({"checkpoint": a.checkpoint, "window": a.window, "mpc": MPC, "rows": rows}, indent=1))
    print(f"wrote {a.json}")


if __name__ == "__main__":
    main()
