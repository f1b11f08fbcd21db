"""The serial protocol in Python: every frame type round-trips, the stream decoder
resynchronises after garbage and counts what it drops (docs/protocol.md)."""

import pytest
from cobs import cobs

from pamplate_driver import protocol as p

FRAMES = [
    p.Hello(1, 1, 2, 3, 2, 5000, 100, 100, b"pamplate-mega"),
    p.Sensor(123, 1123, 1523, 511, 300, 650, 3, -5, 7, -32768, 100, -200, 16384, 42),
    p.Status(1000, 4, 100, 100, 5000, 7500, 10, 1, 2, 3, 4, 5),
    p.Fault(p.FAULT_COMMAND_TIMEOUT, 101),
    p.Command(5000, 10000, 2**32 - 1),
    p.Config(100, 100),
    p.HelloRequest(),
]


@pytest.mark.parametrize("frame", FRAMES, ids=lambda f: type(f).__name__)
def test_every_frame_type_round_trips(frame):
    wire = p.encode(frame, 513)
    assert wire.endswith(b"\x00") and b"\x00" not in wire[:-1]
    assert len(wire) <= p.MAX_PACKET + 2
    assert p.decode_packet(wire[:-1]) == (513, frame)


def test_crc_is_crc16_ibm_3740():
    # The catalogue's check value of CRC-16/IBM-3740 (CCITT-FALSE) for "123456789".
    assert p.crc16(b"123456789") == 0x29B1


def test_sensor_frame_fits_the_baud_budget():
    # docs/protocol.md: 42 bytes per sensor frame, 10 bits a byte, 200 Hz, 250000 bit/s.
    wire = p.encode(FRAMES[1], 0)
    assert len(wire) == 42
    assert len(wire) * 10 * 200 / 250000 < 0.35


def test_stream_decoder_handles_any_split_of_the_stream():
    stream = b"".join(p.encode(f, i) for i, f in enumerate(FRAMES))
    for cut in range(1, len(stream)):
        decoder = p.StreamDecoder()
        got = list(decoder.feed(stream[:cut])) + list(decoder.feed(stream[cut:]))
        assert [f for _, f in got] == FRAMES
        assert decoder.counters.errors == 0


def test_garbage_is_counted_and_the_next_frame_is_decoded():
    decoder = p.StreamDecoder()
    good = p.encode(FRAMES[1], 0)
    got = list(decoder.feed(b"\x13\x37garbage\x00" + good))
    assert [f for _, f in got] == [FRAMES[1]]
    assert decoder.counters.errors == 1


def test_corrupt_crc_is_counted_not_decoded():
    body = bytearray(cobs.decode(p.encode(FRAMES[4], 0)[:-1]))
    body[3] ^= 0x01
    decoder = p.StreamDecoder()
    assert list(decoder.feed(cobs.encode(bytes(body)) + b"\x00")) == []
    assert decoder.counters.crc == 1


def test_oversize_input_is_dropped_until_the_next_delimiter():
    decoder = p.StreamDecoder()
    got = list(decoder.feed(b"\x41" * 500 + b"\x00" + p.encode(FRAMES[5], 0)))
    assert [f for _, f in got] == [FRAMES[5]]
    assert decoder.counters.oversize == 1 and decoder.counters.errors == 1


def test_sequence_gaps_count_as_dropped_frames_and_hello_restarts():
    decoder = p.StreamDecoder()
    sensor = FRAMES[1]
    stream = p.encode(sensor, 10) + p.encode(sensor, 11) + p.encode(sensor, 14) + p.encode(FRAMES[0], 0)
    stream += p.encode(sensor, 1) + p.encode(sensor, 0xFFFF) + p.encode(sensor, 0)
    assert len(list(decoder.feed(stream))) == 7
    # 12 and 13 are missing. After the HELLO, 1 then 0xFFFF is a jump by more than half
    # the sequence range: a restart whose HELLO was lost (a resync), not 65533 lost frames.
    assert decoder.counters.dropped == 2
    assert decoder.counters.resyncs == 1


def test_empty_blocks_between_delimiters_are_not_errors():
    decoder = p.StreamDecoder()
    assert [f for _, f in decoder.feed(b"\x00\x00" + p.encode(FRAMES[3], 0) + b"\x00")] == [FRAMES[3]]
    assert decoder.counters.errors == 0


def test_hello_names_the_firmware():
    assert FRAMES[0].firmware == "pamplate-mega 1.2.3"
    assert FRAMES[0].firmware_name == b"pamplate-mega".ljust(16, b"\x00")
