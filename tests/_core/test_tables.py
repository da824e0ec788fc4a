"""CSV tables (dbnoil._core.tables): exact floats, atomic writes, bounded reading."""

from __future__ import annotations

import os
import threading

import pytest

from dbnoil._core.tables import read_csv, write_csv
from dbnoil.errors import DataFormatError


def test_round_trip_is_exact(tmp_path) -> None:
    write_csv(tmp_path / "t.csv", ["a", "b"], [[0.1 + 0.2, 3], [1e-320, "x"]])
    rows = read_csv(tmp_path / "t.csv")
    assert [float(r["a"]) for r in rows] == [0.1 + 0.2, 1e-320] and rows[1]["b"] == "x"


def test_a_fifo_or_a_device_run_log_is_refused_at_once(tmp_path) -> None:
    """A FIFO at runs/<key>.log.csv hung a resumed reproduction forever; a symlink to
    /dev/zero grew its memory until MemoryError: both are one DataFormatError now."""
    fifo = tmp_path / "run.log.csv"
    os.mkfifo(fifo)
    box: list[BaseException | None] = []

    def read() -> None:
        try:
            read_csv(fifo)
            box.append(None)
        except BaseException as exc:
            box.append(exc)

    worker = threading.Thread(target=read, daemon=True)
    worker.start()
    worker.join(5.0)
    if worker.is_alive():
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
        pytest.fail("reading a FIFO blocked")
    assert isinstance(box[0], DataFormatError) and "FIFO" in str(box[0])
    zero = tmp_path / "zero.log.csv"
    zero.symlink_to("/dev/zero")
    with pytest.raises(DataFormatError, match="device") as info:
        read_csv(zero)
    assert info.value.path == str(zero)


def test_a_table_beyond_the_limit_or_not_utf8_is_a_data_error(tmp_path) -> None:
    path = tmp_path / "big.csv"
    path.write_text("a\n" + "1\n" * 100)
    with pytest.raises(DataFormatError, match="too large"):
        read_csv(path, max_bytes=50)
    path.write_bytes(b"a\n\xff\xfe\n")
    with pytest.raises(DataFormatError, match="UTF-8"):
        read_csv(path)
