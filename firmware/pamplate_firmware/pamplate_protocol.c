/* See pamplate_protocol.h and docs/protocol.md. Little-endian fields, packed by hand
 * so the layout does not depend on the compiler's struct padding. */
#include "pamplate_protocol.h"

#include <string.h>
#ifdef __AVR__
#include <util/crc16.h>
#endif

uint16_t pp_crc16(const uint8_t *data, size_t length) {
  /* CRC-16/IBM-3740: poly 0x1021, init 0xFFFF, no reflection, no final XOR. */
  uint16_t crc = 0xFFFF;
#ifdef __AVR__
  /* avr-libc's XMODEM step is the same polynomial, unreflected, in a few cycles a
   * byte instead of a bit loop (with init 0xFFFF it is IBM-3740). */
  while (length--) crc = _crc_xmodem_update(crc, *data++);
#else
  while (length--) {
    crc ^= (uint16_t)(*data++) << 8;
    for (uint8_t bit = 0; bit < 8; bit++) crc = (crc & 0x8000) ? (uint16_t)((crc << 1) ^ 0x1021) : (uint16_t)(crc << 1);
  }
#endif
  return crc;
}

size_t pp_cobs_encode(const uint8_t *in, size_t length, uint8_t *out) {
  size_t code_at = 0, written = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < length; i++) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = written++;
      code = 1;
    } else {
      out[written++] = in[i];
      code++;
    }
  }
  out[code_at] = code;
  return written;
}

int pp_cobs_decode(const uint8_t *in, size_t length, uint8_t *out, size_t capacity) {
  size_t read = 0, written = 0;
  while (read < length) {
    uint8_t code = in[read++];
    if (code == 0 || read + code - 1 > length) return -1;
    for (uint8_t i = 1; i < code; i++) {
      if (in[read] == 0 || written >= capacity) return -1;
      out[written++] = in[read++];
    }
    if (code != 0xFF && read < length) {
      if (written >= capacity) return -1;
      out[written++] = 0;
    }
  }
  return (int)written;
}

/* Little-endian writers and readers over a cursor. */
static uint8_t *put8(uint8_t *p, uint8_t v) { *p++ = v; return p; }
static uint8_t *put16(uint8_t *p, uint16_t v) { *p++ = (uint8_t)v; *p++ = (uint8_t)(v >> 8); return p; }
static uint8_t *put32(uint8_t *p, uint32_t v) { p = put16(p, (uint16_t)v); return put16(p, (uint16_t)(v >> 16)); }
static const uint8_t *get8(const uint8_t *p, uint8_t *v) { *v = *p++; return p; }
static const uint8_t *get16(const uint8_t *p, uint16_t *v) { *v = (uint16_t)(p[0] | (p[1] << 8)); return p + 2; }
static const uint8_t *get32(const uint8_t *p, uint32_t *v) {
  uint16_t lo, hi;
  p = get16(p, &lo);
  p = get16(p, &hi);
  *v = ((uint32_t)hi << 16) | lo;
  return p;
}
static const uint8_t *geti16(const uint8_t *p, int16_t *v) {
  uint16_t u;
  p = get16(p, &u);
  *v = (int16_t)u;
  return p;
}

static uint8_t payload_size(uint8_t type) {
  switch (type) {
    case PP_HELLO: return 27;
    case PP_SENSOR: return 35;
    case PP_STATUS: return 26;
    case PP_FAULT: return 3;
    case PP_COMMAND: return 8;
    case PP_CONFIG: return 4;
    case PP_HELLO_REQUEST: return 0;
    default: return 0xFF;
  }
}

static uint8_t *pack_payload(const pp_frame *f, uint8_t *p) {
  switch (f->type) {
    case PP_HELLO: {
      const pp_hello *h = &f->u.hello;
      p = put8(p, h->protocol_version);
      p = put8(p, h->firmware_major);
      p = put8(p, h->firmware_minor);
      p = put8(p, h->firmware_patch);
      p = put8(p, h->reset_cause);
      p = put16(p, h->sensor_period_us);
      p = put16(p, h->command_timeout_ms);
      p = put16(p, h->touch_threshold);
      memcpy(p, h->firmware_name, 16);
      return p + 16;
    }
    case PP_SENSOR: {
      const pp_sensor *s = &f->u.sensor;
      p = put32(p, s->x_time_us);
      p = put32(p, s->y_time_us);
      p = put32(p, s->imu_time_us);
      p = put16(p, s->x_raw);
      p = put16(p, s->y_raw);
      p = put16(p, s->pressure_raw);
      p = put8(p, s->flags);
      for (uint8_t i = 0; i < 3; i++) p = put16(p, (uint16_t)s->gyro[i]);
      for (uint8_t i = 0; i < 3; i++) p = put16(p, (uint16_t)s->accel[i]);
      return put32(p, s->command_sequence);
    }
    case PP_STATUS: {
      const pp_status *s = &f->u.status;
      const uint16_t words[11] = {s->fault_flags, s->command_timeout_ms, s->touch_threshold, s->valve_x_mv,
                                  s->valve_y_mv, s->rx_frames, s->rx_crc_errors, s->rx_frame_errors,
                                  s->i2c_errors, s->command_timeouts, s->loop_overruns};
      p = put32(p, s->uptime_ms);
      for (uint8_t i = 0; i < 11; i++) p = put16(p, words[i]);
      return p;
    }
    case PP_FAULT:
      p = put8(p, f->u.fault.code);
      return put16(p, f->u.fault.detail);
    case PP_COMMAND:
      p = put16(p, f->u.command.valve_x_mv);
      p = put16(p, f->u.command.valve_y_mv);
      return put32(p, f->u.command.command_sequence);
    case PP_CONFIG:
      p = put16(p, f->u.config.command_timeout_ms);
      return put16(p, f->u.config.touch_threshold);
    default:
      return p;
  }
}

static void unpack_payload(pp_frame *f, const uint8_t *p) {
  switch (f->type) {
    case PP_HELLO: {
      pp_hello *h = &f->u.hello;
      p = get8(p, &h->protocol_version);
      p = get8(p, &h->firmware_major);
      p = get8(p, &h->firmware_minor);
      p = get8(p, &h->firmware_patch);
      p = get8(p, &h->reset_cause);
      p = get16(p, &h->sensor_period_us);
      p = get16(p, &h->command_timeout_ms);
      p = get16(p, &h->touch_threshold);
      memcpy(h->firmware_name, p, 16);
      break;
    }
    case PP_SENSOR: {
      pp_sensor *s = &f->u.sensor;
      p = get32(p, &s->x_time_us);
      p = get32(p, &s->y_time_us);
      p = get32(p, &s->imu_time_us);
      p = get16(p, &s->x_raw);
      p = get16(p, &s->y_raw);
      p = get16(p, &s->pressure_raw);
      p = get8(p, &s->flags);
      for (uint8_t i = 0; i < 3; i++) p = geti16(p, &s->gyro[i]);
      for (uint8_t i = 0; i < 3; i++) p = geti16(p, &s->accel[i]);
      get32(p, &s->command_sequence);
      break;
    }
    case PP_STATUS: {
      pp_status *s = &f->u.status;
      uint16_t *words[11] = {&s->fault_flags, &s->command_timeout_ms, &s->touch_threshold, &s->valve_x_mv,
                             &s->valve_y_mv, &s->rx_frames, &s->rx_crc_errors, &s->rx_frame_errors,
                             &s->i2c_errors, &s->command_timeouts, &s->loop_overruns};
      p = get32(p, &s->uptime_ms);
      for (uint8_t i = 0; i < 11; i++) p = get16(p, words[i]);
      break;
    }
    case PP_FAULT:
      p = get8(p, &f->u.fault.code);
      get16(p, &f->u.fault.detail);
      break;
    case PP_COMMAND:
      p = get16(p, &f->u.command.valve_x_mv);
      p = get16(p, &f->u.command.valve_y_mv);
      get32(p, &f->u.command.command_sequence);
      break;
    case PP_CONFIG:
      p = get16(p, &f->u.config.command_timeout_ms);
      get16(p, &f->u.config.touch_threshold);
      break;
    default:
      break;
  }
}

size_t pp_encode(const pp_frame *frame, uint8_t *wire) {
  uint8_t packet[PP_MAX_PACKET];
  uint8_t *p = put16(put8(packet, frame->type), frame->sequence);
  p = pack_payload(frame, p);
  p = put16(p, pp_crc16(packet, (size_t)(p - packet)));
  size_t length = pp_cobs_encode(packet, (size_t)(p - packet), wire);
  wire[length] = 0;
  return length + 1;
}

int pp_decode(const uint8_t *block, size_t length, pp_frame *frame) {
  uint8_t packet[PP_MAX_PACKET];
  if (length > PP_MAX_BLOCK) return PP_ERR_OVERSIZE;
  int size = pp_cobs_decode(block, length, packet, sizeof packet);
  if (size < PP_HEADER_SIZE + PP_CRC_SIZE) return PP_ERR_FRAMING;
  uint16_t received;
  get16(packet + size - PP_CRC_SIZE, &received);
  if (pp_crc16(packet, (size_t)(size - PP_CRC_SIZE)) != received) return PP_ERR_CRC;
  frame->type = packet[0];
  get16(packet + 1, &frame->sequence);
  uint8_t expected = payload_size(frame->type);
  if (expected == 0xFF) return PP_ERR_TYPE;
  if (size - PP_HEADER_SIZE - PP_CRC_SIZE != expected) return PP_ERR_LENGTH;
  unpack_payload(frame, packet + PP_HEADER_SIZE);
  return PP_OK;
}

int pp_receive(pp_receiver *receiver, uint8_t byte, pp_frame *frame) {
  if (byte != 0) {
    if (receiver->length < sizeof receiver->buffer) {
      receiver->buffer[receiver->length++] = byte;
    } else {
      receiver->overflow = 1;
    }
    return 0;
  }
  int result;
  if (receiver->overflow) {
    result = PP_ERR_OVERSIZE;
  } else if (receiver->length == 0) {
    result = 0; /* back-to-back delimiters */
  } else {
    int status = pp_decode(receiver->buffer, receiver->length, frame);
    result = status == PP_OK ? 1 : status;
  }
  receiver->length = 0;
  receiver->overflow = 0;
  return result;
}
