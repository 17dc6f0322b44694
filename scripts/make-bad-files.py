#!/usr/bin/env python3
"""Regenerate tests/data/bad/: damaged and foreign files that every reader must refuse with a
clear error (never a crash, never a partial read). Made from the good files in tests/data/good/
(a dustybox run: `dustysph run dustybox --set setup.nx=4 --set run.t_end=0.01 ...`).
Each file's name says what is wrong with it."""
import os
import struct

ROOT = os.path.join(os.path.dirname(__file__), "..", "tests", "data")
good = open(os.path.join(ROOT, "good", "dustybox_00001"), "rb").read()
ckpt = open(os.path.join(ROOT, "good", "dustybox_00001.checkpoint"), "rb").read()


def records(b):
    """Offsets of (start marker, payload, end marker) of every record."""
    out, p = [], 0
    while p < len(b):
        n = struct.unpack_from("<i", b, p)[0]
        out.append((p, p + 4, p + 4 + n))
        p += 8 + n
    return out


recs = records(good)
bad = {}
bad["dump_empty"] = b""
bad["dump_truncated_in_header"] = good[:300]
bad["dump_truncated_in_arrays"] = good[:-100]
b = bytearray(good)
b[recs[5][2]] ^= 0x40  # an end marker that does not match its start marker
bad["dump_bad_end_marker"] = bytes(b)
b = bytearray(good)
b[recs[3][0]:recs[3][0] + 4] = struct.pack("<i", -5)  # a Fortran sub-record marker
bad["dump_negative_marker"] = bytes(b)
b = bytearray(good)
b[recs[1][1]] = ord("S")  # a small dump
bad["dump_small_dump"] = bytes(b)
b = bytearray(good)
b[recs[1][1] + 1] = ord("U")  # an untagged (pre-2018) dump
bad["dump_untagged"] = bytes(b)
b = bytearray(good)
b[recs[0][1]:recs[0][1] + 4] = struct.pack(">i", 60769)  # big-endian capture pattern
bad["dump_big_endian"] = bytes(b)
# the record after the capture pattern, the id and the eight header blocks is nblockarrays
k, n_empty = 2, 0
for _ in range(8):
    k += 1 if struct.unpack_from("<i", good, recs[k][1])[0] == 0 else 3
nb = recs[k]
assert struct.unpack_from("<i", good, nb[1])[0] == 2, "nblockarrays of a one-block dump is 2"
b = bytearray(good)
b[nb[1]:nb[1] + 4] = struct.pack("<i", 2**31 - 1)
bad["dump_absurd_nblockarrays"] = bytes(b)
hdr = next(r for r in recs if r[2] - r[1] == 40)
b = bytearray(good)
b[hdr[1]:hdr[1] + 8] = struct.pack("<q", 2**60)  # 2^60 particles
bad["dump_absurd_particle_count"] = bytes(b)
bad["dump_trailing_bytes"] = good + b"\0" * 13
bad["dump_is_text"] = b"this is not a Phantom dump\n" * 4
bad["checkpoint_truncated"] = ckpt[: len(ckpt) // 2]
b = bytearray(ckpt)
b[len(ckpt) // 3] ^= 0x01
bad["checkpoint_one_bit_flipped"] = bytes(b)
bad["checkpoint_is_a_dump.checkpoint"] = good
bad["ev_not_numbers.ev"] = b"# [01        time]   [02        ekin]\n  1.0E+00  nan-ish\n"
for name, data in bad.items():
    with open(os.path.join(ROOT, "bad", name), "wb") as f:
        f.write(data)
print(f"wrote {len(bad)} files to {os.path.join(ROOT, 'bad')}")
