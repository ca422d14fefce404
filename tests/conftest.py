import os
import pathlib

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
PRICE_FILE = pathlib.Path(os.environ.get("WARP_CSTR_PRICE_FILE",
                                         REPO.parent / "shared" / "data" / "at_day_ahead_2015_2018.csv"))


@pytest.fixture(scope="session")
def price_file() -> pathlib.Path:
    if not PRICE_FILE.is_file():
        pytest.skip(f"real price data not found at {PRICE_FILE} (set WARP_CSTR_PRICE_FILE to its path)")
    return PRICE_FILE

