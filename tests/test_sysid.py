import json
import pathlib

import numpy as np
import pytest
import torch

from training.identification.data import DataConfig, generate, load, load_or_generate, save
from training.identification.loss import prediction_rmse, windows
from training.identification.sysid import SysIdConfig, run, train_seed
from training.models.koopman import KoopmanConfig, KoopmanModel
from warp_cstr import ConfigError, integrate, load_config
from warp_cstr import constants as C

REPO = pathlib.Path(__file__).resolve().parents[1]
SMALL = DataConfig(num_trajectories=12, hours=24, num_train=9, seed=1)


@pytest.fixture(scope="module")
def small_data():
    return generate(SMALL)


def test_model_shapes_and_rollout():
    m = KoopmanModel(seed=0)
    x0, u = torch.zeros(5, 2, dtype=torch.float64), torch.zeros(5, 7, 2, dtype=torch.float64)
    assert m.encode(x0).shape == (5, 8) and m.decode(m.encode(x0)).shape == (5, 2)
    assert m.rollout_latent(m.encode(x0), u).shape == (5, 7, 8) and m.rollout(x0, u).shape == (5, 7, 2)
    assert m.A.shape == (8, 8) and m.B.shape == (8, 2) and m.C.shape == (2, 8)
    assert (m.A - torch.eye(8, dtype=torch.float64)).abs().max() < 0.1  # near identity
    sizes = [layer.out_features for layer in m.encoder if isinstance(layer, torch.nn.Linear)]
    assert sizes == [4, 6, 8]
    z = m.encode(x0)
    assert torch.allclose(m.step(z, u[:, 0]), z @ m.A.T + u[:, 0] @ m.B.T)


def test_save_load_round_trip(tmp_path):
    m = KoopmanModel(KoopmanConfig(hidden=(5, 3)), seed=3)
    m.save(tmp_path / "m.pt", seed=3)
    m2 = KoopmanModel.load(tmp_path / "m.pt")
    assert m2.config == m.config and m2.extra == {"seed": 3}
    for (k, a), (_, b) in zip(m.state_dict().items(), m2.state_dict().items()):
        assert torch.equal(a, b), k
    torch.save({"kind": "other"}, tmp_path / "x.pt")
    with pytest.raises(ValueError, match="not a Koopman model"):
        KoopmanModel.load(tmp_path / "x.pt")
    with pytest.raises(FileNotFoundError):
        KoopmanModel.load(tmp_path / "missing.pt")


def test_same_seed_same_model(small_data):
    cfg = load_config(SysIdConfig, None, ["train.max_epochs=2", "train.batches_per_epoch=5", "loss.rollout_steps=3"])
    cfg.data = SMALL
    a, _ = train_seed(cfg, small_data, seed=4, log=lambda *_: None)
    b, _ = train_seed(cfg, small_data, seed=4, log=lambda *_: None)
    c, _ = train_seed(cfg, small_data, seed=5, log=lambda *_: None)
    assert all(torch.equal(p, q) for p, q in zip(a.parameters(), b.parameters()))
    assert not torch.equal(a.A, c.A)


def test_data_generation_matches_the_plant(small_data):
    d = small_data
    assert d.x.shape == (12, 97, 2) and d.u.shape == (12, 96, 2)
    assert np.abs(d.u).max() <= 1.0
    assert np.array_equal(d.u[:, ::4], d.u[:, 1::4]) and np.array_equal(d.u[:, ::4], d.u[:, 3::4])  # held 1 h
    assert np.allclose(d.x[:, 0], C.scale_x(np.array(C.X_SS)))
    # replay three hours of trajectory 2 through warp_cstr.integrate
    x = C.unscale_x(torch.as_tensor(d.x[2:3, 0]))
    for h in range(3):
        q = integrate(x, C.unscale_u(torch.as_tensor(d.u[2:3, 4 * h])))
        assert torch.allclose(C.scale_x(q[0]), torch.as_tensor(d.x[2, 4 * h + 1:4 * h + 5]), rtol=0, atol=1e-12)
        x = q[:, -1]
    assert d.train[0].shape[0] == 9 and d.val[0].shape[0] == 3


def test_data_file_reuse_and_mismatch(tmp_path, small_data):
    path = tmp_path / "d.npz"
    save(small_data, path)
    assert np.array_equal(load(path, SMALL).x, small_data.x)
    other = DataConfig(num_trajectories=12, hours=24, num_train=9, seed=2)
    with pytest.raises(ValueError, match=r"different config: seed: file 1, config 2"):
        load(path, other)
    d, p = load_or_generate(DataConfig(num_trajectories=12, hours=24, num_train=9, seed=1, path=str(path)),
                            log=lambda *_: None)
    assert p == path and np.array_equal(d.x, small_data.x)
    (tmp_path / "junk.npz").write_text("no")
    with pytest.raises(ValueError, match="not a system-identification data file"):
        load(tmp_path / "junk.npz", SMALL)


def test_unknown_config_key_is_refused(tmp_path):
    bad = tmp_path / "s.yaml"
    bad.write_text("loss:\n  rollout_stpes: 3\n")
    with pytest.raises(ConfigError, match=r"loss: unknown key\(s\) rollout_stpes"):
        load_config(SysIdConfig, bad)
    assert load_config(SysIdConfig, REPO / "configs" / "sysid.yaml") == SysIdConfig()


def test_training_lowers_validation_loss_and_beats_untrained_prediction(small_data):
    cfg = load_config(SysIdConfig, None, ["train.max_epochs=30", "train.patience=30", "train.lr=3e-3",
                                          "loss.rollout_steps=4"])
    cfg.data = SMALL
    untrained = KoopmanModel(cfg.model, seed=0)
    x_va, u_va = windows(*small_data.val, 4)
    from training.identification.loss import sysid_loss
    with torch.no_grad():
        loss0 = float(sysid_loss(untrained, x_va, u_va, cfg.loss)["total"])
    model, info = train_seed(cfg, small_data, seed=0, log=lambda *_: None)
    assert info["val_loss"] < 0.2 * loss0
    # scaled RMSE after 1 h, averaged over c and T (measured: untrained 0.42, trained 0.03 on these data)
    err = lambda m: np.mean(list(prediction_rmse(m, *small_data.val, {"1h": 4})["1h"].values()))  # noqa: E731
    assert err(model) < 0.25 * err(untrained)


def test_run_writes_everything(tmp_path):
    cfg = load_config(SysIdConfig, None, [f"out_dir={tmp_path}", "name=t", "num_seeds=2", "train.max_epochs=2",
                                          "train.batches_per_epoch=3", "loss.rollout_steps=2"])
    cfg.data = DataConfig(num_trajectories=6, hours=10, num_train=4)
    metrics = run(cfg, log=lambda *_: None)
    out = tmp_path / "t"
    for f in ("model.pt", "seeds.json", "metrics.json", "prediction.png", "config.yaml"):
        assert (out / f).is_file(), f
    seeds = json.loads((out / "seeds.json").read_text())
    assert set(seeds) == {"0", "1"}
    assert metrics["val_loss"] == min(s["val_loss"] for s in seeds.values())
    assert set(metrics["prediction_rmse_scaled"]) >= {"1h", "3h", "9h"}
    assert len(list((out / "tb").glob("seed_*/events.out.tfevents.*"))) == 2
    assert KoopmanModel.load(out / "model.pt").extra["seed"] == metrics["best_seed"]


# --- data schemes (SPEC 4 revised) ------------------------------------------------------------------------------

def test_the_first_versions_data_keeps_its_file_name():
    first = DataConfig(controls="uniform", restart=False)
    assert first.default_path().name == "sysid_data_ebfa4d51992c.npz"
    assert DataConfig().default_path() != first.default_path()
    with pytest.raises(ValueError, match="controls must be one of"):
        DataConfig(controls="sine")


def test_restarts_start_again_at_the_steady_state_and_no_window_crosses_them():
    cfg = DataConfig(num_trajectories=16, hours=48, num_train=12, seed=2, controls="uniform", restart=True)
    data = generate(cfg)
    assert (~data.valid).sum() > 0  # uniform controls leave the region within hours, so restarts happen
    x_ss = C.scale_x(torch.tensor(C.X_SS, dtype=torch.float64)).numpy()
    hour_ends = data.x[:, C.N_QUARTERS::C.N_QUARTERS]  # [n, hours, 2]
    for i, k in zip(*np.nonzero(~data.valid)):
        assert k % C.N_QUARTERS == C.N_QUARTERS - 1  # only the hour's last quarter leads into a restart
        assert np.allclose(data.x[i, k + 1], x_ss)
    assert (hour_ends[:, :-1] ** 2 - 1 <= 1 + 1e-12).all()  # no hour ends beyond the restart rule
    # every other transition is the plant's: re-simulate each valid hour from its stored start
    for i in range(3):
        for h in range(cfg.hours):
            k = h * C.N_QUARTERS
            quarters = integrate(torch.as_tensor(C.unscale_x(torch.as_tensor(data.x[i, k])))[None],
                                 C.unscale_u(torch.as_tensor(data.u[i, k]))[None])
            ok = data.valid[i, k:k + C.N_QUARTERS]
            sim = C.scale_x(quarters[0]).numpy()
            assert np.allclose(sim[ok], data.x[i, k + 1:k + 1 + C.N_QUARTERS][ok], atol=1e-9)
    xw, uw = windows(*data.train, 8)
    xw_all, _ = windows(data.train[0], data.train[1], None, 8)
    assert len(xw) < len(xw_all)
    assert not any(np.allclose(w[j + 1], x_ss) and not np.allclose(w[j], x_ss) and (w[j] ** 2 > 1.5).any()
                   for w in xw.numpy() for j in range(8))  # no window jumps from far out back to the steady state


def test_controls_around_the_steady_state_are_held_and_bounded():
    cfg = DataConfig(num_trajectories=20, hours=96, num_train=15, seed=3, controls="around_ss", restart=False)
    data = generate(cfg)
    u = data.u[:, ::C.N_QUARTERS]  # hourly
    assert np.abs(u).max() <= 1 and data.valid.all()
    u_ss = C.scale_u(torch.tensor(C.U_SS, dtype=torch.float64)).numpy()
    assert np.abs(np.median(u, axis=(0, 1)) - u_ss).max() < 0.1
    changes = (np.abs(np.diff(u, axis=1)) > 0).any(-1).mean()
    assert 0.3 < changes < 0.6  # holds of 1 to 4 hours: a new level in about 40 % of the hours
    share = (np.abs(data.x) <= 1.2).all(-1).mean()
    uniform = DataConfig(num_trajectories=20, hours=96, num_train=15, seed=3, controls="uniform", restart=False)
    share_uniform = (np.abs(generate(uniform).x) <= 1.2).all(-1).mean()
    assert share > share_uniform


def test_saved_data_keep_their_restarts(tmp_path):
    cfg = DataConfig(num_trajectories=6, hours=24, num_train=4, seed=5, restart=True)
    data = generate(cfg)
    save(data, tmp_path / "d.npz")
    back = load(tmp_path / "d.npz", cfg)
    assert np.array_equal(back.valid, data.valid) and np.array_equal(back.x, data.x)
