"""Fetch the real prices: the Austrian day-ahead prices of Open Power System Data, into a user cache.

    python -m warp_cstr.fetch                      # download, extract, check; then prices: auto finds the file
    python -m warp_cstr.fetch --from-file time_series_60min_singleindex.csv   # a copy downloaded by hand
    python -m warp_cstr.fetch --where               # where the file goes (and whether it is there)

Source: Open Power System Data. 2020. Data Package Time series. Version 2020-10-06.
https://doi.org/10.25832/time_series/2020-10-06 (primary data: ENTSO-E Transparency Platform), file
time_series_60min_singleindex.csv, column AT_price_day_ahead. The data have no open licence ("might be subject to
copyright... consult the primary data owner"), so the project ships none of it; cite the package when you publish.

The command writes the two-column CSV (utc_timestamp, price_eur_mwh; one row per hour 2015-01-01T00Z ..
2018-12-31T23Z, empty where the source has no price) to the cache folder ($WARP_CSTR_CACHE_DIR, else
$XDG_CACHE_HOME/warp-cstr, else ~/.cache/warp-cstr) and checks its SHA-256 against the file the results were made
with. Nothing half-written is ever left at the target: the download and the extract go to temporary files first.
"""
from __future__ import annotations

import argparse
import csv
import http.client
import os
import pathlib
import sys
import tempfile
import time
import urllib.error
import urllib.request

from .interrupt import exit_on_interrupt
from .prices import PRICE_FILE_NAME as FILE_NAME
from .prices import PriceDataError, cached_price_file, file_sha256, read_price_csv

VERSION = "2020-10-06"
DOI = "https://doi.org/10.25832/time_series/2020-10-06"
URL = f"https://data.open-power-system-data.org/time_series/{VERSION}/time_series_60min_singleindex.csv"
COLUMN = "AT_price_day_ahead"
EXTRACT_COLUMN = "price_eur_mwh"  # the column of the two-column file this command writes
FIRST_HOUR, LAST_HOUR = "2015-01-01T00", "2018-12-31T23"
# of the extract of the default version, column and hours (the file the committed results were made with)
SHA256 = "cf7336a8b177a1f88f7a88b0656dcbb847172847150197d5c694fe6e1d0107d0"
CHUNK = 1 << 20


class FetchError(RuntimeError):
    """A download or extract that did not give the expected file; the message says what to do instead."""


def manual_steps(target: pathlib.Path) -> str:
    return (f"download the prices by hand: the file time_series_60min_singleindex.csv of the "
            f"OPSD time-series package, version {VERSION} ({DOI}), then `python -m warp_cstr.fetch --from-file "
            f"PATH` writes {target}; or point WARP_CSTR_PRICE_FILE at any OPSD-format price CSV")


def download(url: str, dest: pathlib.Path, timeout: float = 60.0, log=print) -> None:
    """`url` to `dest` with progress lines; raises FetchError when the connection fails or ends early."""
    try:
        response = urllib.request.urlopen(url, timeout=timeout)
    except (urllib.error.URLError, OSError) as e:
        raise FetchError(f"cannot reach {url} ({getattr(e, 'reason', e)})") from None
    total = int(response.headers.get("Content-Length") or 0)
    done, last = 0, 0.0
    with response, open(dest, "wb") as f:
        while True:
            try:
                chunk = response.read(CHUNK)
            except (OSError, http.client.HTTPException) as e:  # a reset connection, IncompleteRead
                raise FetchError(f"the download of {url} broke off after {done / 1e6:.1f} MB ({e!r})") from None
            if not chunk:
                break
            f.write(chunk)
            done += len(chunk)
            if time.monotonic() - last > 1.0:
                last = time.monotonic()
                share = f" of {total / 1e6:.1f} MB ({100 * done / total:.0f} %)" if total else ""
                log(f"  downloaded {done / 1e6:.1f} MB{share}")
    if total and done != total:
        raise FetchError(f"the download of {url} broke off after {done} of {total} bytes")
    log(f"  downloaded {done / 1e6:.1f} MB")


def extract(source: pathlib.Path, dest: pathlib.Path, column: str = COLUMN, first: str = FIRST_HOUR,
            last: str = LAST_HOUR, log=print) -> int:
    """The two-column CSV of `column` for the hours first..last (every hour a row, empty where the source has no
    price) from an OPSD single-index CSV, or from a two-column extract like the one this writes (its
    price_eur_mwh column is taken when `column` is the default and absent); returns the number of prices found.
    Every price is checked before anything is written: a field that is not a finite number is an error naming
    its line."""
    import math

    import numpy as np

    hours = np.arange(np.datetime64(first, "h"), np.datetime64(last, "h") + 1)
    values = {}
    with open(source, newline="") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        header = [h.strip().lstrip("\ufeff") for h in header] if header else header
        if not header or "utc_timestamp" not in header:
            raise FetchError(f"{source}: not an OPSD time-series CSV (no utc_timestamp column in its header)")
        if column not in header and column == COLUMN and EXTRACT_COLUMN in header:
            log(f"{source}: no column {COLUMN}; taking {EXTRACT_COLUMN} (a two-column extract, as this command "
                "writes)")
            column = EXTRACT_COLUMN
        if column not in header:
            hint = (f"; it has {EXTRACT_COLUMN}: pass --column {EXTRACT_COLUMN}" if EXTRACT_COLUMN in header else
                    " (an OPSD time-series CSV of another version?)")
            raise FetchError(f"{source}: no column {column}{hint}")
        i_t, i_p = header.index("utc_timestamp"), header.index(column)
        for line, row in enumerate(reader, start=2):
            if len(row) > max(i_t, i_p) and row[i_p].strip():
                text = row[i_p].strip()
                try:
                    value = float(text)
                except ValueError:
                    value = math.nan
                if not math.isfinite(value):
                    raise FetchError(f"{source}:{line}: the price {text!r} at {row[i_t]} is not a finite number; "
                                     "nothing was written")
                values[row[i_t].strip()[:13]] = text
    with open(dest, "w", newline="") as f:
        f.write("utc_timestamp,price_eur_mwh\n")
        for h in hours:
            key = str(h)
            f.write(f"{key}:00:00Z,{_number(values[key]) if key in values else ''}\n")
    found = sum(str(h) in values for h in hours)
    if found == 0:
        raise FetchError(f"{source}: no {column} price between {first} and {last}")
    return found


def _number(text: str) -> str:
    """A price as the file writes it: a whole number without decimals (OPSD's hourly means are rounded)."""
    value = float(text)
    return str(int(value)) if value.is_integer() else repr(value)


def fetch(target: pathlib.Path | None = None, url: str = URL, from_file: pathlib.Path | None = None,
          expected_sha256: str | None = SHA256, column: str = COLUMN, first: str = FIRST_HOUR, last: str = LAST_HOUR,
          timeout: float = 60.0, log=print) -> pathlib.Path:
    """Download (or take `from_file`), extract and check the price CSV; returns where it was written. On any
    failure nothing is left at `target` or beside it."""
    target = pathlib.Path(target or cached_price_file())
    target.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=target.parent, prefix=".fetch-") as tmp:
        raw = pathlib.Path(from_file) if from_file else pathlib.Path(tmp) / "opsd.csv"
        if from_file is None:
            log(f"downloading {url}")
            try:
                download(url, raw, timeout, log)
            except FetchError as e:
                raise FetchError(f"{e}. Offline? Then {manual_steps(target)}") from None
        elif not raw.is_file():
            raise FetchError(f"--from-file {raw}: no such file")
        part = pathlib.Path(tmp) / FILE_NAME
        found = extract(raw, part, column, first, last, log)
        try:  # the file as every later command reads it, before it is put where they find it
            read_price_csv(part)
        except PriceDataError as e:
            raise FetchError(f"the extract of {raw} would not be readable ({e}); nothing was written") from None
        digest = file_sha256(part)
        if expected_sha256 and digest != expected_sha256:
            raise FetchError(f"the extracted prices have SHA-256 {digest}, not the expected {expected_sha256}: the "
                             f"source is not the OPSD time-series version {VERSION} (or it changed); nothing was "
                             "written. Pass --sha256 '' to accept it anyway (results will not be comparable)")
        os.replace(part, target)
    log(f"wrote {target} ({found} hourly prices {first} .. {last}, sha256 {digest})")
    return target


@exit_on_interrupt("fetch", "nothing was written")
def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--url", default=URL, help=f"the OPSD CSV (default: version {VERSION})")
    p.add_argument("--from-file", type=pathlib.Path, default=None, help="a copy of that CSV downloaded by hand")
    p.add_argument("--out", type=pathlib.Path, default=None, help=f"default: {cached_price_file()}")
    p.add_argument("--sha256", default=SHA256, help="the expected hash of the extract ('' : no check)")
    p.add_argument("--column", default=COLUMN)
    p.add_argument("--first-hour", default=FIRST_HOUR)
    p.add_argument("--last-hour", default=LAST_HOUR)
    p.add_argument("--timeout", type=float, default=60.0, help="seconds without an answer before giving up")
    p.add_argument("--where", action="store_true", help="print where the file goes and whether it is there")
    a = p.parse_intermixed_args(argv)
    target = a.out or cached_price_file()
    if a.where:
        print(f"{target} ({'present' if target.is_file() else 'missing'})")
        return
    try:
        fetch(target, a.url, a.from_file, a.sha256 or None, a.column, a.first_hour, a.last_hour, a.timeout,
              log=lambda line: print(line, file=sys.stderr, flush=True))
    except (FetchError, OSError, ValueError) as e:
        sys.exit(f"fetch: {e}")
    print(f"prices: auto now finds {target}")


if __name__ == "__main__":
    main()
