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
