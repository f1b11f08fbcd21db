/* Host check of the firmware's protocol code against firmware/protocol_vectors.txt.
 * Each vector line is "name wire-hex expected..."; this prints "name <what the C
 * decoder makes of the bytes>" in the same words, so the test can compare it with
 * the expectation and with the Python decoder. Valid frames are also re-encoded and
 * must give back the same bytes. Usage: vector_check VECTORS_FILE */
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "../pamplate_firmware/pamplate_protocol.h"

static const char *error_name(int result) {
  switch (result) {
    case PP_ERR_FRAMING: return "framing";
    case PP_ERR_CRC: return "crc";
    case PP_ERR_TYPE: return "unknown_type";
    case PP_ERR_LENGTH: return "length";
    case PP_ERR_OVERSIZE: return "oversize";
    default: return "unknown";
  }
}

static void print_frame(const pp_frame *f) {
  switch (f->type) {
    case PP_HELLO: {
      const pp_hello *h = &f->u.hello;
      printf(" type=Hello seq=%u protocol_version=%u firmware_major=%u firmware_minor=%u firmware_patch=%u "
             "reset_cause=%u sensor_period_us=%u command_timeout_ms=%u touch_threshold=%u firmware_name=%.16s",
             f->sequence, h->protocol_version, h->firmware_major, h->firmware_minor, h->firmware_patch,
             h->reset_cause, h->sensor_period_us, h->command_timeout_ms, h->touch_threshold, h->firmware_name);
      break;
    }
    case PP_SENSOR: {
      const pp_sensor *s = &f->u.sensor;
      printf(" type=Sensor seq=%u x_time_us=%lu y_time_us=%lu imu_time_us=%lu x_raw=%u y_raw=%u pressure_raw=%u "
             "flags=%u gyro_x=%d gyro_y=%d gyro_z=%d accel_x=%d accel_y=%d accel_z=%d command_sequence=%lu",
             f->sequence, (unsigned long)s->x_time_us, (unsigned long)s->y_time_us, (unsigned long)s->imu_time_us,
             s->x_raw, s->y_raw, s->pressure_raw, s->flags, s->gyro[0], s->gyro[1], s->gyro[2], s->accel[0],
             s->accel[1], s->accel[2], (unsigned long)s->command_sequence);
      break;
    }
    case PP_STATUS: {
      const pp_status *s = &f->u.status;
      printf(" type=Status seq=%u uptime_ms=%lu fault_flags=%u command_timeout_ms=%u touch_threshold=%u "
             "valve_x_mv=%u valve_y_mv=%u rx_frames=%u rx_crc_errors=%u rx_frame_errors=%u i2c_errors=%u "
             "command_timeouts=%u loop_overruns=%u",
             f->sequence, (unsigned long)s->uptime_ms, s->fault_flags, s->command_timeout_ms, s->touch_threshold,
             s->valve_x_mv, s->valve_y_mv, s->rx_frames, s->rx_crc_errors, s->rx_frame_errors, s->i2c_errors,
             s->command_timeouts, s->loop_overruns);
      break;
    }
    case PP_FAULT:
      printf(" type=Fault seq=%u code=%u detail=%u", f->sequence, f->u.fault.code, f->u.fault.detail);
      break;
    case PP_COMMAND:
      printf(" type=Command seq=%u valve_x_mv=%u valve_y_mv=%u command_sequence=%lu", f->sequence,
             f->u.command.valve_x_mv, f->u.command.valve_y_mv, (unsigned long)f->u.command.command_sequence);
      break;
    case PP_CONFIG:
      printf(" type=Config seq=%u command_timeout_ms=%u touch_threshold=%u", f->sequence,
             f->u.config.command_timeout_ms, f->u.config.touch_threshold);
      break;
    case PP_HELLO_REQUEST:
      printf(" type=HelloRequest seq=%u", f->sequence);
      break;
  }
}

static size_t from_hex(const char *hex, uint8_t *out, size_t capacity) {
  size_t n = 0;
  for (; hex[0] && hex[1] && n < capacity; hex += 2) {
    unsigned value;
    if (sscanf(hex, "%2x", &value) != 1) break;
    out[n++] = (uint8_t)value;
  }
  return n;
}

int main(int argc, char **argv) {
  if (argc != 2) {
    fprintf(stderr, "usage: vector_check VECTORS_FILE\n");
    return 2;
  }
  FILE *file = fopen(argv[1], "r");
  if (!file) {
    perror(argv[1]);
    return 2;
  }
  char line[2048], name[128], hex[1024];
  int failures = 0;
  while (fgets(line, sizeof line, file)) {
    if (line[0] == '#' || sscanf(line, "%127s %1023s", name, hex) != 2) continue;
    uint8_t wire[512];
    size_t length = from_hex(hex, wire, sizeof wire);
    /* Feed the bytes through the firmware's byte-wise receiver, as the UART does. */
    pp_receiver receiver = {{0}, 0, 0};
    pp_frame frame;
    int result = 0;
    for (size_t i = 0; i < length && result == 0; i++) result = pp_receive(&receiver, wire[i], &frame);
    printf("%s", name);
    if (result == 1) {
      print_frame(&frame);
      uint8_t again[PP_MAX_WIRE];
      size_t again_length = pp_encode(&frame, again);
      if (again_length != length || memcmp(again, wire, length) != 0) {
        printf(" reencode=MISMATCH");
        failures++;
      }
    } else {
      printf(" error=%s", result == 0 ? "incomplete" : error_name(result));
    }
    printf("\n");
  }
  fclose(file);
  return failures ? 1 : 0;
}
