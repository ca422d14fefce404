"""python -m warp_cstr.fetch against a small OPSD-format fixture served on the loopback interface: a download, a
checksum mismatch, a download that breaks off (nothing half-written left), and no network."""
import hashlib
import http.server
import socket
import threading

import pytest

from warp_cstr import fetch
from warp_cstr.prices import cached_price_file, default_price_file, load_prices

FIRST, LAST = "2018-01-01T00", "2018-01-01T23"
# the OPSD single-index layout: other countries' columns around ours, a missing hour, floats written with ".0"
HEADER = "utc_timestamp,cet_cest_timestamp,AT_load_actual_entsoe_transparency,AT_price_day_ahead,DE_price_day_ahead"
ROWS = [f"2018-01-01T{h:02d}:00:00Z,2018-01-01T{h + 1:02d}:00:00+0100,6000,{'' if h == 5 else f'{30 + h}.0'},1"
        for h in range(24)] + ["2018-01-02T00:00:00Z,x,6000,99.0,1"]  # (an hour past LAST: not extracted)
BODY = ("\n".join([HEADER, *ROWS]) + "\n").encode()
EXPECTED = "utc_timestamp,price_eur_mwh\n" + "".join(
    f"2018-01-01T{h:02d}:00:00Z,{'' if h == 5 else 30 + h}\n" for h in range(24))
EXPECTED_SHA = hashlib.sha256(EXPECTED.encode()).hexdigest()


class Handler(http.server.BaseHTTPRequestHandler):
    def do_GET(self):
        self.send_response(200)
        self.send_header("Content-Length", str(len(BODY)))
        self.end_headers()
        if self.path == "/broken.csv":  # promises the whole body, sends a third of it, hangs up
            self.wfile.write(BODY[: len(BODY) // 3])
            self.wfile.flush()
            self.connection.shutdown(socket.SHUT_RDWR)
            return
        self.wfile.write(BODY)

    def log_message(self, *args):
        pass


@pytest.fixture(scope="module")
def server():
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{httpd.server_address[1]}"
    httpd.shutdown()
    httpd.server_close()


def run(target, url, sha=EXPECTED_SHA, **kw):
    return fetch.fetch(target, url, expected_sha256=sha, first=FIRST, last=LAST, timeout=10, log=lambda *_: None,
                       **kw)


def test_download_extracts_and_checks_the_prices(server, tmp_path):
    target = tmp_path / "cache" / "prices.csv"
    assert run(target, f"{server}/time_series.csv") == target
    assert target.read_text() == EXPECTED
    s = load_prices(target, "2018-01-01T00..2018-01-01T12", max_missing_fraction=0.1)  # the gap filled
    assert s.window_prices[5] == pytest.approx(35.0) and s.sha256 == EXPECTED_SHA
    assert [p.name for p in target.parent.iterdir()] == ["prices.csv"]  # no temporary file left


def test_a_checksum_mismatch_writes_nothing(server, tmp_path):
    target = tmp_path / "prices.csv"
    with pytest.raises(fetch.FetchError, match="not the expected"):
        run(target, f"{server}/time_series.csv", sha="0" * 64)
    assert not any(tmp_path.iterdir())


def test_a_broken_download_leaves_no_half_written_file(server, tmp_path):
    target = tmp_path / "prices.csv"
    with pytest.raises(fetch.FetchError, match="broke off"):
        run(target, f"{server}/broken.csv")
    assert not any(tmp_path.iterdir())


def test_offline_says_what_to_download_and_where(tmp_path, capsys):
    with socket.socket() as s:  # a port nothing listens on
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    target = tmp_path / "prices.csv"
    with pytest.raises(SystemExit) as e:
        fetch.main(["--url", f"http://127.0.0.1:{port}/x.csv", "--out", str(target), "--timeout", "5"])
    message = str(e.value)
    assert "cannot reach" in message and "time_series_60min_singleindex.csv" in message and "2020-10-06" in message
    assert str(target) in message and "--from-file" in message and not target.exists()


def test_from_file_and_prices_auto_find_the_cache(tmp_path, monkeypatch):
    source = tmp_path / "opsd.csv"
    source.write_bytes(BODY)
    monkeypatch.setenv("WARP_CSTR_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("WARP_CSTR_PRICE_FILE")  # (the tests' own hiding of the price file)
    monkeypatch.setattr("warp_cstr.prices.DEFAULT_PRICE_FILE", tmp_path / "no-shared-file.csv")
    assert default_price_file() is None
    fetch.main(["--from-file", str(source), "--first-hour", FIRST, "--last-hour", LAST, "--sha256", EXPECTED_SHA])
    assert cached_price_file() == tmp_path / "cache" / "at_day_ahead_2015_2018.csv"
    assert default_price_file() == cached_price_file() and cached_price_file().read_text() == EXPECTED


def test_from_file_takes_the_projects_own_two_column_extract(tmp_path):
    """Issue 42, 5: the file this command writes (or ../shared/data's) is accepted as a source without --column."""
    extract = tmp_path / "extract.csv"
    extract.write_text(EXPECTED)
    said = []
    target = fetch.fetch(tmp_path / "out.csv", from_file=extract, expected_sha256=EXPECTED_SHA, first=FIRST,
                         last=LAST, log=said.append)
    assert target.read_text() == EXPECTED and any("taking price_eur_mwh" in line for line in said)
    with pytest.raises(fetch.FetchError, match="pass --column price_eur_mwh"):  # another column asked for
        fetch.fetch(tmp_path / "o2.csv", from_file=extract, column="DE_price_day_ahead", first=FIRST, last=LAST,
                    log=lambda *_: None)


@pytest.mark.parametrize("bad", ["nan", "inf", "x12"])
def test_from_file_refuses_a_price_that_is_not_a_number_and_writes_nothing(tmp_path, bad):
    """Issue 42, 5: even with --sha256 '' (no check), a NaN is refused before anything is written."""
    source = tmp_path / "opsd.csv"
    source.write_bytes(BODY.replace(b"37.0", bad.encode()))
    target = tmp_path / "cache" / "prices.csv"
    with pytest.raises(SystemExit, match=rf"opsd.csv:9: the price '{bad}' at 2018-01-01T07:00:00Z is not a finite"):
        fetch.main(["--from-file", str(source), "--out", str(target), "--first-hour", FIRST, "--last-hour", LAST,
                    "--sha256", ""])
    assert not target.exists() and not list(target.parent.glob("*"))


def test_a_price_file_variable_that_names_no_file_is_an_error(tmp_path, monkeypatch):
    """Issue 42, 4: a mistyped WARP_CSTR_PRICE_FILE is never a silent fall-back to synthetic prices; 'none' is."""
    from warp_cstr.prices import PriceDataError, resolve_prices

    monkeypatch.setenv("WARP_CSTR_PRICE_FILE", str(tmp_path / "typo.csv"))
    with pytest.raises(PriceDataError, match=r"WARP_CSTR_PRICE_FILE=.*typo.csv names no file.*'none'"):
        resolve_prices("auto")
    monkeypatch.setenv("WARP_CSTR_PRICE_FILE", "none")
    assert resolve_prices("auto", log=lambda *_: None).source == "synthetic(seed=0)"
    assert resolve_prices("synthetic").source == "synthetic(seed=0)"


def test_simulate_finds_the_fetched_file(tmp_path, monkeypatch, capsys):
    """Issue 42, 4: `python -m warp_cstr` takes what fetch wrote, as `prices: auto` does; --prices auto too."""
    from warp_cstr import __main__ as simulate

    monkeypatch.setenv("WARP_CSTR_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.delenv("WARP_CSTR_PRICE_FILE")
    monkeypatch.setattr("warp_cstr.prices.DEFAULT_PRICE_FILE", tmp_path / "no-shared-file.csv")
    source = tmp_path / "opsd.csv"
    rows = [f"{t}:00:00Z,,1,{30 + i % 24}.0,1" for i, t in enumerate(
        __import__("numpy").arange("2015-03-29T00", "2015-04-10T00", dtype="datetime64[h]").astype(str))]
    source.write_text("\n".join([HEADER, *rows]) + "\n")
    fetch.main(["--from-file", str(source), "--first-hour", "2015-03-29T00", "--last-hour", "2015-04-09T23",
                "--sha256", ""])
    for extra in ([], ["--prices", "auto"]):
        capsys.readouterr()
        with pytest.raises(SystemExit, match="lies outside the data"):  # it read the file (too short for 'train')
            simulate.main(["--num-envs", "2", "--hours", "2", *extra])
    capsys.readouterr()
    simulate.main(["--num-envs", "2", "--hours", "2", "--prices", "synthetic"])
    assert "prices: synthetic(seed=0)" in capsys.readouterr().out
