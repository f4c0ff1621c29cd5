"""Damaged logs: truncated and bit-flipped slices of the real tlogs never raise, and the
reader stops at (and reports) the damage with its byte offset.

600+ seeded cases on small slices (a few KiB each) keep this test fast.
"""

from __future__ import annotations

import random
from pathlib import Path

import pytest

from gcs_planner.replay.logread import LogFormat, LogReport, analyse_tlog_bytes, iter_tlog_records

TLOGS = (
    "brunoolivieri_mavlink-logs/2021-12-08-14-59-44.tlog",
    "brunoolivieri_mavlink-logs/20211208-151342.tlog",
    "ArduPilot_UAVLogViewer/vtol.tlog",
)
CASES_PER_LOG = 210


def _check(report: LogReport, data: bytes) -> None:
    assert isinstance(report, LogReport)
    if report.format is LogFormat.TLOG:
        assert report.packets == report.packets_v1 + report.packets_v2
    assert report.size_bytes == len(data)
    for w in report.warnings:
        assert w.offset_byte is None or 0 <= w.offset_byte <= len(data)
        assert str(w)
    for t in report.transfers:
        assert t.end_s >= t.start_s
    _ = report.main_track()


def _mutate(rng: random.Random, chunk: bytes) -> bytes:
    b = bytearray(chunk)
    kind = rng.randrange(5)
    if kind == 0:  # truncate
        del b[rng.randrange(len(b)):]
    elif kind == 1:  # flip bits
        for _ in range(rng.randint(1, 24)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
    elif kind == 2:  # overwrite a run with random bytes
        i = rng.randrange(len(b))
        for j in range(i, min(len(b), i + rng.randint(1, 64))):
            b[j] = rng.randrange(256)
    elif kind == 3:  # delete or insert bytes (shifts the framing)
        i = rng.randrange(len(b))
        if rng.random() < 0.5:
            del b[i:i + rng.randint(1, 16)]
        else:
            b[i:i] = bytes(rng.randrange(256) for _ in range(rng.randint(1, 16)))
    else:  # flip bits and truncate
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        del b[rng.randrange(len(b)):]
    return bytes(b)


@pytest.mark.parametrize("name", TLOGS)
def test_fuzzed_slices_never_raise(shared_dir: Path, name: str) -> None:
    data = (shared_dir / "mavlink_logs" / name).read_bytes()
    rng = random.Random(f"replay-fuzz:{name}")
    for case in range(CASES_PER_LOG):
        size = rng.randint(64, 6000)
        start = rng.randrange(0, len(data) - size)
        if case % 7 == 0:  # slices that hold the mission handshake of the copter log
            start = max(0, min(len(data) - size, 727400 + rng.randint(-2000, 2000)))
        chunk = _mutate(rng, data[start:start + size])
        report = analyse_tlog_bytes(chunk, path=f"{name}#case{case}")
        _check(report, chunk)


def test_truncated_log_is_read_up_to_the_cut(shared_dir: Path) -> None:
    data = (shared_dir / "mavlink_logs" / TLOGS[0]).read_bytes()[:740_000]
    offsets = [r.offset_byte for r in iter_tlog_records(data)]
    rng = random.Random(7)
    for _ in range(6):
        k = rng.randrange(len(offsets) // 2, len(offsets) - 1)
        cut = offsets[k] + rng.randint(9, 20)  # inside record k, after its magic byte
        report = analyse_tlog_bytes(data[:cut])
        assert report.packets == k  # every record before the cut, none after
        (w,) = report.warnings
        assert w.offset_byte == offsets[k] and "truncated" in w.message
        assert report.bytes_read == offsets[k]


def test_a_corrupted_record_is_skipped_and_reported_where(shared_dir: Path) -> None:
    data = bytearray((shared_dir / "mavlink_logs" / TLOGS[0]).read_bytes()[:200_000])
    records = list(iter_tlog_records(bytes(data)))
    end = records[-1].offset_byte
    data = data[:end + 8 + 6 + data[end + 9] + 2 + (4 if data[end + 8] == 0xFD else 0)]
    assert analyse_tlog_bytes(bytes(data)).warnings == ()
    k = 1000
    victim = records[k].offset_byte
    data[victim + 8 + 7] ^= 0x40  # a payload bit: the CRC no longer matches
    report = analyse_tlog_bytes(bytes(data))
    assert report.packets == len(records) - 1
    (w,) = report.warnings
    assert w.offset_byte == victim
    assert f"bytes {victim}..{records[k + 1].offset_byte}" in w.message


def test_garbage_and_empty_input(shared_dir: Path) -> None:
    for blob in (b"", b"\x00" * 5, b"\xfd" * 300, bytes(range(256)) * 10):
        report = analyse_tlog_bytes(blob)
        assert report.packets == 0
        assert report.tracks == () and report.transfers == ()
        if blob:
            assert report.warnings


ONBOARD = ("ArduPilot_pymavlink/test.BIN", "brunoolivieri_mavlink-logs/2021-12-08_15-42-00.bin",
           "PX4_pyulog/sample_px4_events.ulg", "PX4_pyulog/sample_log_small.ulg")


@pytest.mark.parametrize("name", ONBOARD)
def test_damaged_onboard_logs_never_raise_and_print_nothing(shared_dir: Path, name: str,
                                                            tmp_path: Path, capfd) -> None:
    from gcs_planner.replay.logread import read_log

    data = (shared_dir / "mavlink_logs" / name).read_bytes()
    rng = random.Random(f"onboard:{name}")
    path = tmp_path / Path(name).name
    for case in range(8):
        b = bytearray(data if case % 2 else data[:rng.randint(200, len(data))])
        for _ in range(rng.randint(1, 30)):
            i = rng.randrange(len(b))
            b[i] ^= 1 << rng.randrange(8)
        path.write_bytes(bytes(b))
        report = read_log(path)
        _check(report, bytes(b))
    out, err = capfd.readouterr()
    assert out == "" and err == ""  # third-party readers' prints become warnings (JSON-safe)
