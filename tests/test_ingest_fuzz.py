"""Fuzz: 100,000+ random and mutated frames through the in-process parser and ingester.

Must never raise; every untouched valid frame still yields its sample; counters add up.
"""

from __future__ import annotations

import struct

import numpy as np
from helpers_mavlink import Encoder

from uavfdd.ingest import BytesSource, FrameParser, Ingester
from uavfdd.ingest.frames import BadData, Frame
from uavfdd.samples import Attitude, Imu

N_FRAMES = 100_000
SEED = 20240607


def _unknown_v2_frame(rng: np.random.Generator, seq: int) -> bytes:
    """A MAVLink 2 frame whose message id no dialect defines (CRC cannot be checked)."""
    n = int(rng.integers(1, 40))
    msgid = 0xABCDE
    hdr = struct.pack("<BBBBBBBHB", 0xFD, n, 0, 0, seq & 0xFF, 1, 1, msgid & 0xFFFF, msgid >> 16)
    return hdr + rng.integers(0, 256, n, dtype=np.uint8).tobytes() + b"\x00\x00"


def build_stream(rng: np.random.Generator):
    enc = Encoder(sysid=1)
    parts: list[bytes] = []
    untouched_att: list[int] = []
    untouched_imu: list[int] = []
    n_nan = n_unknown = n_mutated = n_random = 0
    ms = 10_000
    kinds = rng.choice(8, size=N_FRAMES, p=[0.55, 0.15, 0.07, 0.06, 0.05, 0.05, 0.04, 0.03])
    for k in kinds:
        ms += 10
        if k in (0, 1):  # untouched valid frames
            if k == 0:
                parts.append(enc.msg("attitude", ms, 0.1, 0.2, 0.3, 0, 0, 0))
                untouched_att.append(ms)
            else:
                parts.append(enc.msg("scaled_imu", ms, 1, 2, -1000, 3, 4, 5, 0, 0, 0, 0))
                untouched_imu.append(ms)
        elif k == 2:  # bit flips in a valid frame
            f = bytearray(enc.msg("attitude", ms, 0.1, 0.2, 0.3, 0, 0, 0))
            for b in rng.choice(len(f) * 8, size=int(rng.integers(1, 4)), replace=False):  # distinct bits
                f[b // 8] ^= 1 << int(b % 8)
            parts.append(bytes(f))
            n_mutated += 1
        elif k == 3:  # truncated frame
            f = enc.msg("scaled_imu", ms, 1, 2, -1000, 3, 4, 5, 0, 0, 0, 0)
            parts.append(f[: int(rng.integers(1, len(f)))])
            n_mutated += 1
        elif k == 4:  # random bytes
            parts.append(rng.integers(0, 256, int(rng.integers(1, 120)), dtype=np.uint8).tobytes())
            n_random += 1
        elif k == 5:  # NaN payload with a valid CRC
            parts.append(enc.msg("attitude", ms, float("nan"), 0.0, 0.0, 0, 0, 0))
            n_nan += 1
        elif k == 6:  # unknown message id
            parts.append(_unknown_v2_frame(rng, ms))
            n_unknown += 1
        else:  # header-looking garbage: magic + plausible length + random body
            n = int(rng.integers(0, 60))
            magic = 0xFD if rng.random() < 0.5 else 0xFE
            body = rng.integers(0, 256, n + (10 if magic == 0xFD else 6), dtype=np.uint8).tobytes()
            parts.append(bytes([magic, n]) + body[2:] if len(body) > 2 else bytes([magic, n]))
            n_random += 1
    return b"".join(parts), untouched_att, untouched_imu, n_nan, n_unknown, n_mutated, n_random


def test_fuzz_hundred_thousand_frames():
    rng = np.random.default_rng(SEED)
    data, att_ms, imu_ms, n_nan, n_unknown, n_mutated, n_random = build_stream(rng)
    assert len(att_ms) + len(imu_ms) + n_nan + n_unknown + n_mutated + n_random == N_FRAMES
    ing = Ingester()
    items = list(ing.samples(BytesSource(data, chunk=1500)))  # MTU-sized chunks split frames anywhere
    got_att = {round(x.t * 1000) for x in items if isinstance(x, Attitude)}
    got_imu = {round(x.t * 1000) for x in items if isinstance(x, Imu)}
    missing = (set(att_ms) - got_att) | (set(imu_ms) - got_imu)
    assert not missing, f"{len(missing)} untouched frames lost, e.g. {sorted(missing)[:5]}"
    c = ing.stats.counters
    valid = len(att_ms) + len(imu_ms) + n_nan
    # a corrupted frame passes CRC-16 only by chance (~1/65536 per candidate)
    extra = c["frames"] - valid
    assert 0 <= extra <= 3, c
    assert c["samples"] == len(items)
    assert c["nan"] >= n_nan and c["nan"] <= n_nan + extra
    assert c["samples"] + c["nan"] + c["absurd"] + c["out_of_order"] + c["duplicate"] + c["not_selected"] >= valid
    assert c["unknown_id"] >= 0.9 * n_unknown
    assert c["bad_crc"] + c["corrupt"] + c["junk"] + c["truncated"] >= n_mutated
    assert c["invalid"] == 0


def test_parser_chunking_does_not_matter():
    rng = np.random.default_rng(SEED + 1)
    enc = Encoder()
    frames = [enc.msg("attitude", 1000 + k, 0, 0, 0, 0, 0, 0) for k in range(300)]
    blob = bytearray(b"".join(frames))
    for _ in range(40):  # damage some bytes
        blob[int(rng.integers(0, len(blob)))] ^= 0xFF
    def decode(chunk: int) -> list[int]:
        p = FrameParser()
        evs = []
        for i in range(0, len(blob), chunk):
            evs += p.feed(blob[i : i + chunk])
        evs += p.finish()
        return [e.msg.time_boot_ms for e in evs if isinstance(e, Frame)]
    whole = decode(len(blob))
    assert decode(1) == whole and decode(7) == whole and decode(300) == whole
    assert len(whole) >= 300 - 40


def test_parser_never_raises_on_pure_noise():
    rng = np.random.default_rng(SEED + 2)
    p = FrameParser(prefix=8)
    n_bad = 0
    for _ in range(200):
        for ev in p.feed(rng.integers(0, 256, 2000, dtype=np.uint8).tobytes()):
            n_bad += isinstance(ev, BadData)
    p.finish()
    assert n_bad > 0
