"""Hourly day-ahead electricity prices (SPEC section 2): OPSD CSV loader, named windows, gap filling, and a
synthetic generator that serves as the embedded default when no file is given.

A :class:`PriceSeries` holds the prices of a window plus the ``PRICE_HORIZON`` hours after it, so that the
forecast ``p_t .. p_{t+8}`` exists for every hour ``t`` of the window and for the observation reached at its end.
"""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import os
import pathlib
from typing import Optional, Sequence, Union

import numpy as np

from .constants import PRICE_HORIZON

# Named windows, inclusive, UTC (SPEC section 2).
WINDOWS = {
    "train": ("2015-03-29T00", "2018-03-25T23"),
    "test": ("2018-03-26T00", "2018-09-30T23"),
}
PRICE_COLUMNS = ("price_eur_mwh", "AT_price_day_ahead")  # two-column file; original wide OPSD file
TIMESTAMP_COLUMN = "utc_timestamp"

Window = Union[str, Sequence[str]]


class PriceDataError(ValueError):
    """A price file or window that cannot be used; the message names the file, the line or date and the problem."""


@dataclasses.dataclass(frozen=True)
class PriceSeries:
    """Prices of a window [EUR/MWh] with the lookahead needed for the last hour's forecast (for the training
    window taken from its own last hours: decision_end)."""

    prices: np.ndarray  # [n_hours + horizon], float64
    start: np.datetime64  # first hour of the window (UTC, hour resolution)
    n_hours: int
    source: str  # the CSV's path, or "synthetic(seed=N)"
    sha256: Optional[str] = None  # of the CSV file's bytes (None: synthetic)
    horizon: int = PRICE_HORIZON  # the known prices an observation carries (SPEC 2: 9; issue 41: a setting)
    window_end: Optional[np.datetime64] = None  # the window's last hour as asked for (before decision_end)

    def __post_init__(self):
        check_horizon(self.horizon)
        if self.prices.shape != (self.n_hours + self.horizon,):
            raise ValueError(f"PriceSeries: expected {self.n_hours + self.horizon} prices ({self.n_hours} hours and "
                             f"a look-ahead of {self.horizon}), got shape {self.prices.shape}")
        if not np.isfinite(self.prices).all():
            raise ValueError("PriceSeries: prices must be finite")

    @property
    def timestamps(self) -> np.ndarray:
        """The window's hours (without the lookahead), datetime64[h]."""
        return self.start + np.arange(self.n_hours).astype("timedelta64[h]")

    @property
    def window_prices(self) -> np.ndarray:
        return self.prices[: self.n_hours]

    def __len__(self) -> int:
        return self.n_hours

    def with_horizon(self, horizon: int) -> "PriceSeries":
        """The same window from the same source with another look-ahead (itself if it has that one already)."""
        if horizon == self.horizon:
            return self
        if self.window_end is None:
            raise ValueError(f"prices of {self.source}: made without their window's end, so they cannot be made again "
                             f"with {horizon} known prices; resolve them with resolve_prices(..., horizon={horizon})")
        window = (str(self.start), str(self.window_end))
        if self.sha256 is None:  # synthetic(seed=N)
            return synthetic_prices(window, int(self.source.split("=")[1].rstrip(")")), horizon)
        return load_prices(self.source, window, horizon=horizon)

    @property
    def provenance(self) -> str:
        """What the prices are, the same on every machine: "sha256:<the file's hash>" or "synthetic(seed=N)"."""
        return f"sha256:{self.sha256}" if self.sha256 else self.source


MAX_HORIZON = 48  # the most known prices an observation may carry (day-ahead prices: at most 36 h are known)


def check_horizon(horizon) -> int:
    """A clear error for a price horizon (known prices per observation) that is not an integer in 1..MAX_HORIZON."""
    if isinstance(horizon, bool) or not isinstance(horizon, (int, np.integer)) or not 1 <= horizon <= MAX_HORIZON:
        raise ValueError(f"horizon_hours (the known prices an observation carries) must be an integer in "
                         f"1..{MAX_HORIZON}, got {horizon!r}")
    return int(horizon)


def source_id(source: str | None, sha256: str | None = None) -> str:
    """A short name of a price source for tables: "file sha256:cf7336a8b177" or "synthetic(seed=0)" (records
    written before the hash was kept: "file <name>")."""
    if sha256:
        return f"file sha256:{sha256[:12]}"
    if source is None:
        return "unknown"
    if source.startswith("synthetic"):
        return source
    return f"file {pathlib.Path(source).name}"


def file_sha256(path: Union[str, pathlib.Path]) -> str:
    """The SHA-256 of a file's bytes, read in blocks (a downloaded OPSD file is about 130 MB)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def resolve_window(window: Window) -> tuple[np.datetime64, np.datetime64]:
    """'train', 'test', 'START..END' or (START, END) -> inclusive first and last hour.

    START and END are ISO dates or date-hours; a bare END date includes that whole day.
    """
    if isinstance(window, str):
        if window in WINDOWS:
            window = WINDOWS[window]
        elif ".." in window:
            window = tuple(window.split("..", 1))
        else:
            raise PriceDataError(f"unknown price window {window!r}: use one of {sorted(WINDOWS)}, "
                                 "'START..END' or a (start, end) pair of ISO dates")
    if len(window) != 2:
        raise PriceDataError(f"a price window needs a start and an end, got {window!r}")
    try:
        start = np.datetime64(str(window[0]).rstrip("Z"), "h")
        end_str = str(window[1]).rstrip("Z")
        end = np.datetime64(end_str, "h")
        if len(end_str) == 10:  # a date: through its last hour
            end = end + np.timedelta64(23, "h")
    except ValueError as e:
        raise PriceDataError(f"price window {window!r}: {e}") from None
    if end < start:
        raise PriceDataError(f"price window {window!r} ends before it starts")
    return start, end


def decision_end(start: np.datetime64, end: np.datetime64, horizon: int = PRICE_HORIZON) -> np.datetime64:
    """The last hour a controller acts in on the window start..end. A window that ends before the test window but
    within the look-ahead of it (the training window) stops `horizon` hours early, so that its last observation's
    look-ahead is its own last hours: no test price reaches training, validation or tuning."""
    test_start = np.datetime64(WINDOWS["test"][0], "h")
    ahead = np.timedelta64(horizon, "h")
    if end < test_start <= end + ahead:
        end = test_start - ahead - np.timedelta64(1, "h")
        if end < start:
            raise PriceDataError(f"a window ending within {horizon} h of the test window's start "
                                 f"({test_start}) needs more than {horizon} h")
    return end


def read_price_csv(path: Union[str, pathlib.Path], column: str | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Read an OPSD-format CSV: hourly ``utc_timestamp`` and a price column; empty fields are missing (NaN).

    Returns timestamps (datetime64[h], strictly increasing) and prices (float64).
    """
    path = pathlib.Path(path)
    if not path.is_file():
        raise PriceDataError(f"{path}: price file not found")
    with path.open(newline="") as f:
        reader = csv.reader(f)
        try:
            header = next(reader)
        except StopIteration:
            raise PriceDataError(f"{path}: the file is empty") from None
        header = [h.strip().lstrip("\ufeff") for h in header]
        if TIMESTAMP_COLUMN not in header:
            raise PriceDataError(f"{path}: no '{TIMESTAMP_COLUMN}' column (columns: {_shorten(header)})")
        candidates = (column,) if column else PRICE_COLUMNS
        found = [c for c in candidates if c in header]
        if not found:
            raise PriceDataError(f"{path}: no price column {' or '.join(repr(c) for c in candidates)} "
                                 f"(columns: {_shorten(header)})")
        i_t, i_p = header.index(TIMESTAMP_COLUMN), header.index(found[0])
        stamps, values = [], []
        for line, row in enumerate(reader, start=2):
            if not row:
                continue
            if len(row) <= max(i_t, i_p):
                raise PriceDataError(f"{path}:{line}: expected at least {max(i_t, i_p) + 1} fields, got {len(row)}")
            stamp, raw = row[i_t].strip(), row[i_p].strip()
            try:
                stamps.append(np.datetime64(stamp.rstrip("Z").replace(" ", "T"), "h"))
            except ValueError:
                raise PriceDataError(f"{path}:{line}: malformed timestamp {stamp!r}") from None
            if raw == "":
                values.append(np.nan)
                continue
            try:
                v = float(raw)
            except ValueError:
                raise PriceDataError(f"{path}:{line}: non-numeric price {raw!r} at {stamp}") from None
            if not np.isfinite(v):
                raise PriceDataError(f"{path}:{line}: price {raw!r} at {stamp} is not finite")
            values.append(v)
    if not stamps:
        raise PriceDataError(f"{path}: no data rows")
    t = np.array(stamps, dtype="datetime64[h]")
    steps = np.diff(t).astype(int)
    if (steps <= 0).any():
        bad = int(np.argmax(steps <= 0))
        raise PriceDataError(f"{path}:{bad + 3}: timestamp {t[bad + 1]} does not follow {t[bad]} "
                             "(timestamps must increase)")
    return t, np.array(values, dtype=float)


def load_prices(path: Union[str, pathlib.Path], window: Window = "train", *, column: str | None = None,
                max_missing_fraction: float = 0.05, max_gap_hours: int = 48, horizon: int = PRICE_HORIZON
                ) -> PriceSeries:
    """Prices of `window` from an OPSD-format CSV, missing hours filled by linear interpolation.

    Raises PriceDataError when the window lies outside the data, or when more than `max_missing_fraction` of its
    hours, or more than `max_gap_hours` in a row, are missing.
    """
    t, p = read_price_csv(path, column)
    start, end = resolve_window(window)
    if start < t[0] or end > t[-1]:
        raise PriceDataError(f"{path}: window {start} .. {end} lies outside the data ({t[0]} .. {t[-1]})")
    horizon = check_horizon(horizon)
    window_end, end = end, decision_end(start, end, horizon)
    # A regular hourly grid over the window and its lookahead; rows absent from the file count as missing.
    grid = start + np.arange(int((end - start).astype(int)) + 1 + horizon).astype("timedelta64[h]")
    in_data = grid <= t[-1]
    values = np.full(grid.shape, np.nan)
    pos = np.searchsorted(t, grid[in_data])
    hit = (pos < len(t)) & (t[np.minimum(pos, len(t) - 1)] == grid[in_data])
    values[np.flatnonzero(in_data)[hit]] = p[pos[hit]]
    n_hours = int((end - start).astype(int)) + 1
    missing = np.isnan(values[in_data])
    n_missing = int(missing[:n_hours].sum())
    if n_missing > max_missing_fraction * n_hours:
        raise PriceDataError(f"{path}: {n_missing} of {n_hours} hours missing in window {start} .. {end} "
                             f"(first at {grid[np.argmax(missing)]}); at most {max_missing_fraction:.0%} allowed")
    gap_start, gap_len = _longest_run(missing)
    if gap_len > max_gap_hours:
        raise PriceDataError(f"{path}: {gap_len} consecutive hours missing from {grid[gap_start]} "
                             f"(at most {max_gap_hours} allowed)")
    ok = np.flatnonzero(~np.isnan(values))
    if len(ok) == 0:
        raise PriceDataError(f"{path}: no price in window {start} .. {end}")
    # Linear interpolation inside; the lookahead past the end of the data repeats the last value.
    filled = np.interp(np.arange(len(grid)), ok, values[ok])
    return PriceSeries(prices=filled, start=start, n_hours=n_hours, source=str(path), sha256=file_sha256(path),
                       horizon=horizon, window_end=window_end)


def _longest_run(mask: np.ndarray) -> tuple[int, int]:
    best_start, best_len, run_start = 0, 0, None
    for i, m in enumerate(np.append(mask, False)):
        if m and run_start is None:
            run_start = i
        elif not m and run_start is not None:
            if i - run_start > best_len:
                best_start, best_len = run_start, i - run_start
            run_start = None
    return best_start, best_len


def _shorten(names: list[str], n: int = 8) -> str:
    return ", ".join(names[:n]) + (f", ... ({len(names)} in all)" if len(names) > n else "")


# --- synthetic prices ---------------------------------------------------------------------------------------
# Mean and hour-of-day profiles (UTC) of the training window 2015-03-29 .. 2018-03-25, in EUR/MWh relative to
# the mean, for weekdays, Saturdays and Sundays; the residual is modelled as a fast plus a slow AR(1) process
# whose variances and lag-1 / lag-24 correlations match the training window's (std 11.7, 0.96, 0.64).
SYNTH_MEAN = 32.08
SYNTH_PROFILE = {
    "weekday": [-8.3, -9.3, -9.2, -7.2, -1.3, 6.3, 11.9, 11.1, 8.7, 7.0, 4.9, 3.1,
                2.1, 2.4, 3.8, 7.2, 12.0, 13.9, 11.4, 6.7, 2.8, -1.2, -4.3, -6.0],
    "saturday": [-6.6, -7.8, -8.3, -8.1, -7.0, -5.5, -2.7, -0.8, -0.8, -2.0, -3.7, -5.7,
                 -7.4, -7.4, -6.0, -2.2, 2.8, 4.9, 3.4, -0.1, -2.4, -4.9, -8.9, -12.2],
    "sunday": [-14.5, -15.7, -16.5, -16.6, -16.2, -15.6, -13.8, -12.0, -11.4, -10.8, -11.4, -14.1,
               -16.5, -16.6, -14.0, -8.3, -1.8, 2.1, 2.3, 0.2, -1.4, -3.8, -7.5, -9.7],
}
SYNTH_AR = ((0.90, 6.0), (0.99, 10.0))  # (lag-1 coefficient per hour, stationary std) of the two components


def synthetic_prices(window: Window = "train", seed: int = 0, horizon: int = PRICE_HORIZON) -> PriceSeries:
    """Synthetic hourly prices for `window`: daily and weekly pattern of the training window plus AR noise. Made
    over the window and a look-ahead of PRICE_HORIZON hours, then cut, so that an hour's price does not depend on
    the cut; a longer look-ahead continues that series (the AR noise from its last values, a noise stream of its
    own), so that the window's prices are the same for every horizon."""
    start, end = resolve_window(window)
    horizon = check_horizon(horizon)
    n_hours = int((decision_end(start, end, horizon) - start).astype(int)) + 1
    hours = start + np.arange(int((end - start).astype(int)) + 1 + max(horizon, PRICE_HORIZON)
                              ).astype("timedelta64[h]")
    hour_of_day = hours.astype(int) % 24
    weekday = (hours.astype("datetime64[D]").astype(int) + 3) % 7  # 0 = Monday (1970-01-01 was a Thursday)
    profile = np.where(weekday[:, None] == 5, SYNTH_PROFILE["saturday"],
                       np.where(weekday[:, None] == 6, SYNTH_PROFILE["sunday"], SYNTH_PROFILE["weekday"]))
    pattern = profile[np.arange(len(hours)), hour_of_day]
    base = int((end - start).astype(int)) + 1 + PRICE_HORIZON  # the first version's length
    rng, more = np.random.default_rng(seed), np.random.default_rng([seed, 1])
    noise = np.zeros(len(hours))
    for phi, std in SYNTH_AR:
        e = rng.normal(0.0, std * np.sqrt(1.0 - phi**2), base)
        e = np.r_[e, more.normal(0.0, std * np.sqrt(1.0 - phi**2), len(hours) - base)]
        a = np.empty(len(hours))
        a[0] = rng.normal(0.0, std)
        for i in range(1, len(hours)):
            a[i] = phi * a[i - 1] + e[i]
        noise += a
    prices = np.round(SYNTH_MEAN + pattern + noise, 2)[: n_hours + horizon]
    return PriceSeries(prices=prices, start=start, n_hours=n_hours, source=f"synthetic(seed={seed})",
                       horizon=horizon, window_end=end)


PRICE_FILE_NAME = "at_day_ahead_2015_2018.csv"
DEFAULT_PRICE_FILE = pathlib.Path(__file__).resolve().parents[2] / "shared" / "data" / PRICE_FILE_NAME


def cache_dir() -> pathlib.Path:
    """Where `python -m warp_cstr.fetch` puts the prices: $WARP_CSTR_CACHE_DIR, else $XDG_CACHE_HOME/warp-cstr,
    else ~/.cache/warp-cstr."""
    if os.environ.get("WARP_CSTR_CACHE_DIR"):
        return pathlib.Path(os.environ["WARP_CSTR_CACHE_DIR"])
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base) / "warp-cstr"


def cached_price_file() -> pathlib.Path:
    return cache_dir() / PRICE_FILE_NAME


NO_PRICE_FILE = "none"  # WARP_CSTR_PRICE_FILE=none: look for no price file (synthetic prices; CI's second pass)


def default_price_file() -> pathlib.Path | None:
    """$WARP_CSTR_PRICE_FILE if set, else the file `python -m warp_cstr.fetch` writes into the user cache, else the
    shared data file beside the repository; None if none is there (or the variable says ``none``). A variable
    that is set but names no file is an error naming it, never a silent fall-back to synthetic prices."""
    env = os.environ.get("WARP_CSTR_PRICE_FILE")
    if env is not None and env.strip():
        if env.strip().lower() == NO_PRICE_FILE:
            return None
        if not pathlib.Path(env).is_file():
            raise PriceDataError(f"WARP_CSTR_PRICE_FILE={env} names no file; point it at the price CSV, set it to "
                                 f"'{NO_PRICE_FILE}' for synthetic prices, or unset it to find the fetched file")
        return pathlib.Path(env)
    return next((p for p in (cached_price_file(), DEFAULT_PRICE_FILE) if p.is_file()), None)


def get_prices(path: Union[str, pathlib.Path, None] = None, window: Window = "train", seed: int = 0,
               horizon: int = PRICE_HORIZON, **kwargs) -> PriceSeries:
    """Prices from `path` if given, else the synthetic default for the same window."""
    if path is None:
        return synthetic_prices(window, seed, horizon)
    return load_prices(path, window, horizon=horizon, **kwargs)


SYNTHETIC = "synthetic"  # prices: synthetic (or null): the embedded generator's prices, whatever files exist


def resolve_prices(spec: Union[str, pathlib.Path, None], window: Window = "train", log=print,
                   horizon: int = PRICE_HORIZON) -> PriceSeries:
    """A run's `prices` setting as a series with `horizon` known prices per observation: "auto" (the price file of
    default_price_file(), else synthetic prices, said in the log), "synthetic" or None (synthetic), or a CSV
    path."""
    if spec == "auto":
        path = default_price_file()
        if path is None:
            log("prices: no price file found (get it with `python -m warp_cstr.fetch`, or set WARP_CSTR_PRICE_FILE); "
                "using synthetic prices")
        return get_prices(path, window, horizon=horizon)
    if spec is None or str(spec).lower() == SYNTHETIC:
        return synthetic_prices(window, horizon=horizon)
    return get_prices(spec, window, horizon=horizon)
