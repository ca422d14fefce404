import numpy as np
import pytest

from warp_cstr.constants import PRICE_HORIZON
from warp_cstr.prices import PriceDataError, get_prices, load_prices, resolve_window, synthetic_prices


def write(tmp_path, text, name="prices.csv"):
    p = tmp_path / name
    p.write_text(text)
    return p


def hourly_csv(n=48, start="2018-01-01T00", header="utc_timestamp,price_eur_mwh", value=lambda i: str(i)):
    t0 = np.datetime64(start, "h")
    lines = [header] + [f"{t0 + np.timedelta64(i, 'h')}:00:00Z,{value(i)}" for i in range(n)]
    return "\n".join(lines) + "\n"


def test_real_file_test_window(price_file):
    s = load_prices(price_file, "test")
    assert s.n_hours == 4536
    assert s.window_prices.mean() == pytest.approx(44.58, abs=0.005)
    assert str(s.timestamps[0]) == "2018-03-26T00" and str(s.timestamps[-1]) == "2018-09-30T23"
    assert len(s.prices) == 4536 + PRICE_HORIZON  # the last hour's forecast comes from the data after it


def test_real_file_train_window_fills_gaps(price_file):
    s = load_prices(price_file, "train")
    assert s.n_hours == 26232 - PRICE_HORIZON and np.isfinite(s.prices).all()  # (the look-ahead inside: below)
    assert s.window_prices.mean() == pytest.approx(32.07, abs=0.01)
    assert s.window_prices.std() == pytest.approx(14.01, abs=0.01)


def test_wide_opsd_format(tmp_path):
    text = hourly_csv(header="utc_timestamp,cet_cest_timestamp,AT_load,AT_price_day_ahead",
                      value=lambda i: f"2018-01-01T01:00:00+0100,6000,{30 + i}")
    s = load_prices(write(tmp_path, text), "2018-01-01..2018-01-01")
    assert s.n_hours == 24
    assert np.array_equal(s.prices, 30 + np.arange(24 + PRICE_HORIZON))


def test_linear_interpolation_of_missing_hours(tmp_path):
    text = hourly_csv(value=lambda i: "" if i in (5, 6, 7) else str(2 * i))
    s = load_prices(write(tmp_path, text), ("2018-01-01T00", "2018-01-01T23"), max_missing_fraction=0.2)
    assert np.allclose(s.prices[:30], 2 * np.arange(30))


def test_explicit_windows():
    assert resolve_window("2018-01-01..2018-01-02") == (np.datetime64("2018-01-01T00"), np.datetime64("2018-01-02T23"))
    start, end = resolve_window(("2018-01-01T05", "2018-01-01T10"))
    assert (end - start).astype(int) == 5
    with pytest.raises(PriceDataError, match="unknown price window"):
        resolve_window("summer")
    with pytest.raises(PriceDataError, match="ends before it starts"):
        resolve_window("2018-02-01..2018-01-01")


@pytest.mark.parametrize(
    "text, match",
    [
        ("time,price_eur_mwh\n2018-01-01T00:00:00Z,3\n", "no 'utc_timestamp' column"),
        ("utc_timestamp,DE_price\n2018-01-01T00:00:00Z,3\n", "no price column"),
        (hourly_csv(value=lambda i: "abc" if i == 10 else "1"), r"prices.csv:12: non-numeric price 'abc' at 2018-01-01T10"),
        (hourly_csv().replace("2018-01-01T03:00:00Z", "yesterday"), r"prices.csv:5: malformed timestamp"),
        (hourly_csv().replace("2018-01-01T03:00:00Z", "2018-01-01T01:00:00Z"), r"prices.csv:5: .* does not follow"),
        ("", "empty"),
        ("utc_timestamp,price_eur_mwh\n", "no data rows"),
    ],
)
def test_malformed_files_name_file_line_and_problem(tmp_path, text, match):
    with pytest.raises(PriceDataError, match=match):
        load_prices(write(tmp_path, text), "2018-01-01..2018-01-01")


def test_window_outside_data(tmp_path):
    with pytest.raises(PriceDataError, match=r"prices.csv: window 2017-12-31T00 .. 2018-01-01T23 lies outside"):
        load_prices(write(tmp_path, hourly_csv()), "2017-12-31..2018-01-01")


def test_too_many_missing_values(tmp_path):
    text = hourly_csv(n=200, value=lambda i: "" if 20 <= i < 90 else "5")
    path = write(tmp_path, text)
    with pytest.raises(PriceDataError, match=r"70 of 168 hours missing .* \(first at 2018-01-01T20\)"):
        load_prices(path, "2018-01-01..2018-01-07")
    with pytest.raises(PriceDataError, match=r"70 consecutive hours missing from 2018-01-01T20"):
        load_prices(path, "2018-01-01..2018-01-07", max_missing_fraction=0.5)


def test_missing_file(tmp_path):
    with pytest.raises(PriceDataError, match="not found"):
        load_prices(tmp_path / "nope.csv")


def test_synthetic_prices_close_to_training_statistics(price_file):
    real = load_prices(price_file, "train").window_prices
    synth = synthetic_prices("train", seed=0)
    assert synth.n_hours == len(real)
    p = synth.window_prices
    assert abs(p.mean() - real.mean()) < 2.0 and abs(p.std() - real.std()) < 2.0
    # the daily pattern: the mean hour-of-day profiles correlate strongly
    prof = lambda x: x[: len(x) // 24 * 24].reshape(-1, 24).mean(0)  # noqa: E731
    assert np.corrcoef(prof(p), prof(real))[0, 1] > 0.9
    lag1 = lambda x: np.corrcoef(x[:-1], x[1:])[0, 1]  # noqa: E731
    assert abs(lag1(p) - lag1(real)) < 0.05


def test_synthetic_is_the_default_and_seeded():
    a, b, c = get_prices(None, "test", seed=1), synthetic_prices("test", seed=1), synthetic_prices("test", seed=2)
    assert a.n_hours == 4536 and np.array_equal(a.prices, b.prices) and not np.array_equal(a.prices, c.prices)
    assert a.source.startswith("synthetic")


def test_a_series_knows_its_provenance(tmp_path):
    import hashlib

    from warp_cstr.prices import source_id

    path = write(tmp_path, hourly_csv())
    s = load_prices(path, "2018-01-01T00..2018-01-01T12")
    assert s.sha256 == hashlib.sha256(path.read_bytes()).hexdigest() and s.provenance == f"sha256:{s.sha256}"
    assert synthetic_prices("test", seed=3).provenance == "synthetic(seed=3)"
    assert source_id(s.source, s.sha256) == f"file sha256:{s.sha256[:12]}"
    assert source_id("/old/record/prices.csv") == "file prices.csv" and source_id("synthetic(seed=0)") == "synthetic(seed=0)"


def test_real_file_hash(price_file):
    """The file of the README's fetch command and of the committed results."""
    assert load_prices(price_file, "test").sha256 == "cf7336a8b177a1f88f7a88b0656dcbb847172847150197d5c694fe6e1d0107d0"


def test_no_test_price_reaches_the_training_series(tmp_path):
    """The training series' last hour, look-ahead included, lies before the test window: its last 9 decision
    hours are cut so that their forecast comes from the window itself (the file and the synthetic prices alike)."""
    test_start = resolve_window("test")[0]
    train_start, train_end = resolve_window("train")
    n = int((test_start - train_start).astype(int)) + 24 * 7  # the file runs a week into the test window
    path = write(tmp_path, hourly_csv(n=n, start=str(train_start), value=lambda i: str(40 + i % 24)))
    for s in (load_prices(path, "train"), synthetic_prices("train")):
        last_covered = s.start + np.timedelta64(len(s.prices) - 1, "h")
        assert last_covered < test_start and last_covered == train_end
        assert s.n_hours + PRICE_HORIZON == len(s.prices)
    assert load_prices(path, "2018-03-26..2018-03-28").n_hours == 72  # a test-side window keeps its hours
    inner = load_prices(path, "2017-01-01..2017-01-07")  # a window far from the test window keeps its look-ahead
    assert inner.n_hours == 7 * 24
