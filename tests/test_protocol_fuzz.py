"""Fuzzing the stream decoder (hypothesis): random bytes and mutated valid streams.

It must never raise, never yield a frame that was not sent, count every damaged
block, and decode the first intact frame after the damage."""

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pamplate_driver import protocol as p

u16 = st.integers(0, 0xFFFF)
i16 = st.integers(-32768, 32767)
u32 = st.integers(0, 0xFFFFFFFF)
sensors = st.builds(p.Sensor, u32, u32, u32, st.integers(0, 1023), st.integers(0, 1023), st.integers(0, 1023),
                    st.integers(0, 7), i16, i16, i16, i16, i16, i16, u32)
frames = st.one_of(
    sensors,
    st.builds(p.Command, st.integers(0, 10000), st.integers(0, 10000), u32),
    st.builds(p.Status, u32, u16, u16, u16, u16, u16, u16, u16, u16, u16, u16, u16),
    st.builds(p.Fault, st.integers(1, 6), u16),
)
# Derandomized: the same examples every run (a CRC-16 collision, 1 in 65536, cannot flake CI).
fuzz = settings(max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])


@fuzz
@given(st.binary(max_size=2000), st.lists(st.integers(1, 64), max_size=20))
def test_random_bytes_never_raise_and_every_yield_has_a_valid_crc(data, chunks):
    decoder = p.StreamDecoder()
    got, rest = [], data
    for size in chunks:
        got += list(decoder.feed(rest[:size]))
        rest = rest[size:]
    got += list(decoder.feed(rest))
    for sequence, frame in got:
        assert p.decode_packet(p.encode(frame, sequence)[:-1]) == (sequence, frame)
    blocks = [b for b in data.split(b"\x00")[:-1] if b]
    assert decoder.counters.frames + decoder.counters.errors <= len(blocks) + 1


@fuzz
@given(st.lists(frames, min_size=3, max_size=12), st.data())
def test_mutated_streams_yield_only_sent_frames_count_damage_and_resynchronise(sent, data):
    wires = [p.encode(f, i) for i, f in enumerate(sent)]
    damaged = data.draw(st.integers(1, len(sent) - 2), label="damaged frame")  # a frame before it sets the sequence
    wire = bytearray(wires[damaged])
    mutation = data.draw(st.sampled_from(["flip", "drop", "insert", "truncate"]), label="mutation")
    at = data.draw(st.integers(0, len(wire) - 2), label="position")
    if mutation == "flip":
        wire[at] ^= data.draw(st.integers(1, 255), label="xor")
    elif mutation == "drop":
        del wire[at]
    elif mutation == "insert":
        wire.insert(at, data.draw(st.integers(1, 255), label="byte"))
    else:
        wire = wire[:at] + b"\x00"
    stream = b"".join(wires[:damaged]) + bytes(wire) + b"".join(wires[damaged + 1 :])
    decoder = p.StreamDecoder()
    got = list(decoder.feed(stream))
    sent_pairs = list(enumerate(sent))
    for pair in got:
        assert pair in sent_pairs  # nothing corrupted gets through
    intact = sent_pairs[:damaged] + sent_pairs[damaged + 1 :]
    assert [g for g in got if g[0] != damaged] == intact  # every other frame, in order
    if (damaged, sent[damaged]) not in got:
        assert decoder.counters.dropped == 1  # the gap it left in the sequence
        if wire != b"\x00":  # (cut to nothing, it left no bytes to count as an error)
            assert decoder.counters.errors >= 1
