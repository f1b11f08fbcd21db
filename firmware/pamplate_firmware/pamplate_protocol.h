/* The pamplate serial protocol (docs/protocol.md): COBS framing, CRC-16/IBM-3740,
 * frame layouts. Plain C99 with no Arduino dependency, so the same file is built
 * for the ATmega2560 and on the host (firmware/host/vector_check.c), and checked
 * against firmware/protocol_vectors.txt like the Python side
 * (src/pamplate_driver/pamplate_driver/protocol.py). */
#ifndef PAMPLATE_PROTOCOL_H
#define PAMPLATE_PROTOCOL_H

#include <stddef.h>
#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

#define PP_PROTOCOL_VERSION 1
#define PP_MAX_PACKET 64                      /* header + payload + CRC, before COBS */
#define PP_MAX_BLOCK (PP_MAX_PACKET + 1)   /* COBS adds 1 byte (packets under 254 bytes) */
#define PP_MAX_WIRE (PP_MAX_BLOCK + 1)     /* + the delimiter */
#define PP_HEADER_SIZE 3
#define PP_CRC_SIZE 2

enum pp_type {
  PP_HELLO = 0x01,
  PP_SENSOR = 0x02,
  PP_STATUS = 0x03,
  PP_FAULT = 0x04,
  PP_COMMAND = 0x10,
  PP_CONFIG = 0x11,
  PP_HELLO_REQUEST = 0x12
};

enum pp_flag { PP_FLAG_TOUCHING = 0x01, PP_FLAG_IMU_VALID = 0x02, PP_FLAG_COMMAND_TIMEOUT = 0x04 };

enum pp_fault {
  PP_FAULT_IMU_BUS = 1,
  PP_FAULT_IMU_MISSING = 2,
  PP_FAULT_COMMAND_TIMEOUT = 3,
  PP_FAULT_RX_CRC = 4,
  PP_FAULT_RX_FRAME = 5,
  PP_FAULT_LOOP_OVERRUN = 6
};

enum pp_result {
  PP_OK = 0,
  PP_ERR_FRAMING = -1, /* COBS error or a packet shorter than header + CRC */
  PP_ERR_CRC = -2,
  PP_ERR_TYPE = -3,
  PP_ERR_LENGTH = -4,
  PP_ERR_OVERSIZE = -5
};

typedef struct {
  uint8_t protocol_version, firmware_major, firmware_minor, firmware_patch, reset_cause;
  uint16_t sensor_period_us, command_timeout_ms, touch_threshold;
  char firmware_name[16]; /* NUL padded, not necessarily terminated */
} pp_hello;

typedef struct {
  uint32_t x_time_us, y_time_us, imu_time_us;
  uint16_t x_raw, y_raw, pressure_raw;
  uint8_t flags;
  int16_t gyro[3], accel[3];
  uint32_t command_sequence;
} pp_sensor;

typedef struct {
  uint32_t uptime_ms;
  uint16_t fault_flags, command_timeout_ms, touch_threshold, valve_x_mv, valve_y_mv;
  uint16_t rx_frames, rx_crc_errors, rx_frame_errors, i2c_errors, command_timeouts, loop_overruns;
} pp_status;

typedef struct {
  uint8_t code;
  uint16_t detail;
} pp_fault_frame;

typedef struct {
  uint16_t valve_x_mv, valve_y_mv;
  uint32_t command_sequence;
} pp_command;

typedef struct {
  uint16_t command_timeout_ms, touch_threshold;
} pp_config;

typedef struct {
  uint8_t type;
  uint16_t sequence;
  union {
    pp_hello hello;
    pp_sensor sensor;
    pp_status status;
    pp_fault_frame fault;
    pp_command command;
    pp_config config;
  } u;
} pp_frame;

uint16_t pp_crc16(const uint8_t *data, size_t length);
/* COBS-encode ``length`` bytes (at most 254) into ``out``; returns the encoded length. */
size_t pp_cobs_encode(const uint8_t *in, size_t length, uint8_t *out);
/* COBS-decode; returns the decoded length or -1 if malformed or longer than ``capacity``. */
int pp_cobs_decode(const uint8_t *in, size_t length, uint8_t *out, size_t capacity);
/* Wire bytes of ``frame`` (COBS + trailing zero) into ``wire`` (PP_MAX_WIRE bytes); returns the count. */
size_t pp_encode(const pp_frame *frame, uint8_t *wire);
/* Decode one COBS block (without its delimiter); returns PP_OK or a PP_ERR_*. */
int pp_decode(const uint8_t *block, size_t length, pp_frame *frame);

/* Byte-at-a-time receiver for the firmware's serial input. */
typedef struct {
  uint8_t buffer[PP_MAX_BLOCK];
  uint8_t length;
  uint8_t overflow;
} pp_receiver;

/* Feed one byte; returns 1 and fills ``frame`` when a valid frame completed, 0 while
 * collecting, or a PP_ERR_* when a completed block was bad. */
int pp_receive(pp_receiver *receiver, uint8_t byte, pp_frame *frame);

#ifdef __cplusplus
}
#endif

#endif
