"""Golden vectors (firmware/protocol_vectors.txt): the Python decoder and the
firmware's C code, compiled for the host, make the same of the same bytes."""

import subprocess
from dataclasses import fields

import pytest
from ros_processes import ROOT

from pamplate_driver import protocol as p

VECTORS = ROOT / "firmware" / "protocol_vectors.txt"
FIRMWARE = ROOT / "firmware" / "pamplate_firmware"
ERROR_KINDS = ("crc", "framing", "oversize", "length", "unknown_type")


def vectors():
    for line in VECTORS.read_text().splitlines():
        if line and not line.startswith("#"):
            name, wire, *expected = line.split()
            yield name, bytes.fromhex(wire), " ".join(expected)


def describe(sequence, frame):
    words = [f"type={type(frame).__name__}", f"seq={sequence}"]
    for f in fields(frame):
        value = getattr(frame, f.name)
        if isinstance(value, bytes):
            value = value.rstrip(bytes(1)).decode()
        words.append(f"{f.name}={value}")
    return " ".join(words)


def python_decode(wire):
    decoder = p.StreamDecoder()
    frames = list(decoder.feed(wire))
    if frames:
        return describe(*frames[0])
    return " ".join(f"error={kind}" for kind in ERROR_KINDS if getattr(decoder.counters, kind))


def test_vectors_cover_every_frame_type_and_every_error():
    expected = " ".join(e for _, _, e in vectors())
    for frame_type in p.FRAME_TYPES:
        assert f"type={frame_type.__name__} " in expected + " "
    for kind in ERROR_KINDS:
        assert f"error={kind}" in expected


@pytest.mark.parametrize("name, wire, expected", list(vectors()), ids=lambda v: v if isinstance(v, str) else "")
def test_python_decodes_each_vector(name, wire, expected):
    assert python_decode(wire) == expected


def test_python_encodes_the_valid_vectors_byte_for_byte():
    for _, wire, _ in vectors():
        frames = list(p.StreamDecoder().feed(wire))
        if frames:
            sequence, frame = frames[0]
            assert p.encode(frame, sequence) == wire


@pytest.fixture(scope="module")
def vector_check(tmp_path_factory):
    program = tmp_path_factory.mktemp("host") / "vector_check"
    subprocess.run(["cc", "-std=c99", "-O2", "-Wall", "-Wextra", "-pedantic", "-Werror", "-o", str(program),
                    str(ROOT / "firmware" / "host" / "vector_check.c"), str(FIRMWARE / "pamplate_protocol.c")],
                   check=True, capture_output=True, text=True)
    return program


def test_firmware_c_code_decodes_and_reencodes_each_vector_like_python(vector_check):
    result = subprocess.run([str(vector_check), str(VECTORS)], capture_output=True, text=True, timeout=30)
    assert result.returncode == 0, result.stdout + result.stderr
    c_lines = result.stdout.splitlines()
    assert c_lines == [f"{name} {expected}" for name, _, expected in vectors()]
    assert c_lines == [f"{name} {python_decode(wire)}" for name, wire, _ in vectors()]
