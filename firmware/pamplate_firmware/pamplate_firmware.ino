// pamplate firmware for the Arduino Mega 2560 (docs/protocol.md, docs/driver.md).
//
// Every 5 ms: the 4-wire touchscreen's X, then 1 ms later its Y (each the median of
// 5 ADC samples after a settling delay), then the touch pressure; the MPU6050's
// gyro and accelerometer over I2C; one SENSOR frame to the host. The host's COMMAND
// frames set the two valve PWMs (Timer1, 2 kHz); with no valid command for
// command_timeout_ms (default 100 ms) both go back to neutral (2.5 V PWM = 5 V at
// the valve), which is also where they start at power-on.
#include <Arduino.h>
#include <Wire.h>
#include <avr/wdt.h>

#include "pamplate_protocol.h"

// Pins. Touchscreen wires: X+ X- Y+ Y- on A0-A3 (any analog pins work for the
// sensing side, the drive side only needs digital output).
const uint8_t PIN_XP = A0, PIN_XM = A1, PIN_YP = A2, PIN_YM = A3;
// Valve x on OC1A (pin 11), valve y on OC1B (pin 12), each through its
// PWM-to-0-10 V converter.
const uint8_t PIN_VALVE_X = 11, PIN_VALVE_Y = 12;

const uint32_t BAUD = 250000;            // exact at 16 MHz with U2X (UBRR = 7)
const uint16_t SENSOR_PERIOD_US = 5000;  // 200 Hz
const uint16_t X_TO_Y_US = 1000;         // Y's reading starts 1 ms after the cycle's (its stamp: 0.91-1.0 ms after X's)
const uint16_t SETTLE_US = 100;          // screen RC settling after switching the drive
const uint8_t MEDIAN_SAMPLES = 5;
const uint16_t PWM_TOP = 7999;           // 16 MHz / 8000 = 2 kHz, 8000 steps (1.25 mV at the valve)
const uint16_t NEUTRAL_MV = 5000;
const uint16_t MAX_MV = 10000;
const uint32_t STATUS_PERIOD_MS = 100;
const uint8_t WATCHDOG_PRESCALER = _BV(WDP1) | _BV(WDP0);  // 0.125 s to the interrupt, as much again to the reset
const uint8_t MPU_ADDRESS = 0x68;
const uint32_t WIRE_TIMEOUT_US = 2000;   // a hung I2C bus costs at most 2 ms, then it is reset
const uint32_t IMU_RETRY_MS = 1000;
// Receive work is bounded per call and per sensor cycle, so a flood cannot starve the
// loop: 100 bytes a cycle is 80 % of what the line can bring (125), a COMMAND is 15.
// Beyond that the 64-byte receive buffer overflows and the excess is lost.
const uint8_t RX_BYTES_PER_CALL = 32;
const uint8_t RX_BYTES_PER_CYCLE = 100;
const uint16_t FAULT_INTERVAL_MS = 100;   // at most one FAULT frame per code this often (counters say the rest)
const char FIRMWARE_NAME[16] = "pamplate-mega";
const uint8_t FIRMWARE_MAJOR = 1, FIRMWARE_MINOR = 0, FIRMWARE_PATCH = 0;

// The reset cause, saved before anything clears it. After a watchdog reset the
// ATmega2560 keeps the watchdog running at its shortest timeout, so it is switched
// off here, in .init3, before the C runtime start-up (and long before setup()), or a
// bootloader-less board would reset forever.
//
// The Mega's stock bootloader (stk500v2) reads and clears MCUSR itself, so behind it
// MCUSR is always 0. Then the cause comes from a marker in .noinit RAM, which a reset
// keeps and power-on fills with noise: RUNNING from setup() on, WATCHDOG written by
// the watchdog interrupt just before the watchdog resets the board (docs/protocol.md,
// HELLO). The marker is two words, the second the complement of the first. RUNNING
// left over means a reset that kept RAM: external (DTR, the reset button) or a
// watchdog reset whose interrupt could not run; the firmware cannot tell which.
const uint8_t CAUSE_FROM_MARKER = 0x80;  // reset_cause bit: MCUSR read 0, cause inferred from RAM
const uint16_t MARKER_RUNNING = 0x52A1, MARKER_WATCHDOG = 0x57D0;
uint8_t reset_cause __attribute__((section(".noinit")));
uint16_t reset_marker[2] __attribute__((section(".noinit")));
void early_watchdog_off(void) __attribute__((naked, used, section(".init3")));
void early_watchdog_off(void) {
  reset_cause = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

static void set_marker(uint16_t marker) {
  reset_marker[0] = marker;
  reset_marker[1] = (uint16_t)~marker;
}

static uint8_t infer_reset_cause(void) {
  if (reset_cause != 0) return reset_cause;  // no bootloader in front: MCUSR is the truth
  if (reset_marker[1] != (uint16_t)~reset_marker[0]) return CAUSE_FROM_MARKER | _BV(PORF);  // RAM noise
  if (reset_marker[0] == MARKER_WATCHDOG) return CAUSE_FROM_MARKER | _BV(WDRF);
  return CAUSE_FROM_MARKER;  // RUNNING (or another firmware's marker): a warm reset, cause unknown
}

static uint16_t tx_sequence;
static pp_receiver receiver;
static uint16_t command_timeout_ms = 100;
static uint16_t touch_threshold = 100;
static uint16_t valve_mv[2] = {NEUTRAL_MV, NEUTRAL_MV};
static uint32_t last_command_ms;
static bool timed_out = true;  // neutral until the first command
static uint32_t command_sequence;
static bool imu_ok;
static uint32_t imu_retry_ms;
static uint16_t fault_flags;
static pp_status counters;  // the counter fields of the STATUS frame
static uint32_t next_cycle_us, next_status_ms;
static uint32_t fault_sent_ms[PP_FAULT_LOOP_OVERRUN + 1];
static bool fault_ever_sent[PP_FAULT_LOOP_OVERRUN + 1];
static bool hello_requested, status_requested;  // answered between sensor cycles
static bool may_answer;                          // one HELLO or STATUS a cycle at most
static uint8_t rx_budget = RX_BYTES_PER_CYCLE;   // bytes receive() may still take this cycle
static int32_t last_command_frame = -1;          // header sequence of the last COMMAND applied
static uint8_t boot_cause;                       // infer_reset_cause() at boot, for every HELLO

// Sends `frame`; with `wait` false only if the transmit buffer has room for all of
// it now (returns whether it went), so that answers to the host never block the loop.
static bool send_frame(pp_frame *frame, bool wait) {
  uint8_t wire[PP_MAX_WIRE];
  frame->sequence = tx_sequence;
  size_t length = pp_encode(frame, wire);
  if (!wait && (size_t)Serial.availableForWrite() < length) return false;
  tx_sequence++;
  Serial.write(wire, length);
  return true;
}

static void send(pp_frame *frame) { send_frame(frame, true); }

static uint16_t fault_bit(uint8_t fault) { return 1u << (fault - 1); }

static void send_fault(uint8_t code, uint16_t detail) {
  uint32_t now = millis();
  if (fault_ever_sent[code] && now - fault_sent_ms[code] < FAULT_INTERVAL_MS) return;
  fault_ever_sent[code] = true;
  fault_sent_ms[code] = now;
  pp_frame frame;
  frame.type = PP_FAULT;
  frame.u.fault.code = code;
  frame.u.fault.detail = detail;
  send(&frame);
}

static bool send_hello(bool wait) {
  pp_frame frame;
  frame.type = PP_HELLO;
  pp_hello *h = &frame.u.hello;
  h->protocol_version = PP_PROTOCOL_VERSION;
  h->firmware_major = FIRMWARE_MAJOR;
  h->firmware_minor = FIRMWARE_MINOR;
  h->firmware_patch = FIRMWARE_PATCH;
  h->reset_cause = boot_cause;
  h->sensor_period_us = SENSOR_PERIOD_US;
  h->command_timeout_ms = command_timeout_ms;
  h->touch_threshold = touch_threshold;
  memcpy(h->firmware_name, FIRMWARE_NAME, sizeof h->firmware_name);
  return send_frame(&frame, wait);
}

static bool send_status(bool wait) {
  pp_frame frame;
  frame.type = PP_STATUS;
  frame.u.status = counters;
  pp_status *s = &frame.u.status;
  s->uptime_ms = millis();
  s->fault_flags = fault_flags;
  s->command_timeout_ms = command_timeout_ms;
  s->touch_threshold = touch_threshold;
  s->valve_x_mv = valve_mv[0];
  s->valve_y_mv = valve_mv[1];
  return send_frame(&frame, wait);
}

// Valves -------------------------------------------------------------------------

static uint16_t mv_to_compare(uint16_t mv) {
  uint32_t compare = (uint32_t)mv * (PWM_TOP + 1) / MAX_MV;
  // Compare = TOP holds the pin high (datasheet, fast PWM); above TOP the match
  // would never come, which the datasheet leaves undescribed.
  return compare > PWM_TOP ? PWM_TOP : (uint16_t)compare;
}

static void set_valves(uint16_t x_mv, uint16_t y_mv) {
  valve_mv[0] = x_mv > MAX_MV ? MAX_MV : x_mv;
  valve_mv[1] = y_mv > MAX_MV ? MAX_MV : y_mv;
  OCR1A = mv_to_compare(valve_mv[0]);
  OCR1B = mv_to_compare(valve_mv[1]);
}

static void valves_start_neutral(void) {
  // Timer1 fast PWM with TOP = ICR1 (mode 14), non-inverting, no prescaler. The
  // compare values are neutral before the pins become outputs.
  TCCR1A = 0;
  TCCR1B = 0;
  ICR1 = PWM_TOP;
  set_valves(NEUTRAL_MV, NEUTRAL_MV);
  TCCR1A = _BV(COM1A1) | _BV(COM1B1) | _BV(WGM11);
  TCCR1B = _BV(WGM13) | _BV(WGM12) | _BV(CS10);
  pinMode(PIN_VALVE_X, OUTPUT);
  pinMode(PIN_VALVE_Y, OUTPUT);
}

static void command_watchdog(void) {
  uint32_t since = millis() - last_command_ms;
  if (!timed_out && since > command_timeout_ms) {
    timed_out = true;
    set_valves(NEUTRAL_MV, NEUTRAL_MV);
    counters.command_timeouts++;
    fault_flags |= fault_bit(PP_FAULT_COMMAND_TIMEOUT);
    send_fault(PP_FAULT_COMMAND_TIMEOUT, since > 0xFFFF ? 0xFFFF : (uint16_t)since);
  }
}

// Host frames --------------------------------------------------------------------

static void handle(const pp_frame *frame) {
  counters.rx_frames++;
  switch (frame->type) {
    case PP_COMMAND:
      // The same frame twice (a host or link replaying it) must not hold the valves
      // past the command watchdog: apply each frame once.
      if ((int32_t)frame->sequence == last_command_frame) break;
      last_command_frame = frame->sequence;
      set_valves(frame->u.command.valve_x_mv, frame->u.command.valve_y_mv);
      command_sequence = frame->u.command.command_sequence;
      last_command_ms = millis();
      timed_out = false;
      fault_flags &= ~fault_bit(PP_FAULT_COMMAND_TIMEOUT);
      break;
    case PP_CONFIG:
      command_timeout_ms = constrain(frame->u.config.command_timeout_ms, 20, 1000);
      touch_threshold = constrain(frame->u.config.touch_threshold, 1, 1023);
      last_command_frame = -1;  // a (re)connected host counts its frames from 0 again
      status_requested = true;
      break;
    case PP_HELLO_REQUEST:
      hello_requested = true;
      break;
    default:
      break;  // a device frame echoed back: ignore
  }
}

static void receive(void) {
  pp_frame frame;
  for (uint8_t n = 0; n < RX_BYTES_PER_CALL && rx_budget > 0 && Serial.available() > 0; n++, rx_budget--) {
    int result = pp_receive(&receiver, (uint8_t)Serial.read(), &frame);
    if (result == 1) {
      handle(&frame);
    } else if (result == PP_ERR_CRC) {
      send_fault(PP_FAULT_RX_CRC, ++counters.rx_crc_errors);
    } else if (result < 0) {
      send_fault(PP_FAULT_RX_FRAME, ++counters.rx_frame_errors);
    }
  }
}

// Touchscreen --------------------------------------------------------------------

static uint16_t median_read(uint8_t pin, uint32_t *when) {
  uint16_t samples[MEDIAN_SAMPLES];
  uint32_t start = micros();
  for (uint8_t i = 0; i < MEDIAN_SAMPLES; i++) {
    uint16_t value = analogRead(pin);
    uint8_t j = i;
    for (; j > 0 && samples[j - 1] > value; j--) samples[j] = samples[j - 1];  // insertion sort
    samples[j] = value;
  }
  *when = start + (micros() - start) / 2;  // the middle of the sampling window
  return samples[MEDIAN_SAMPLES / 2];
}

// Drive one plate (high to low), leave the other floating, read it at `sense`.
static uint16_t read_axis(uint8_t high, uint8_t low, uint8_t sense, uint8_t floating, uint32_t *when) {
  pinMode(sense, INPUT);
  digitalWrite(sense, LOW);  // no pull-up on the sensing plate
  pinMode(floating, INPUT);
  digitalWrite(floating, LOW);
  pinMode(high, OUTPUT);
  digitalWrite(high, HIGH);
  pinMode(low, OUTPUT);
  digitalWrite(low, LOW);
  delayMicroseconds(SETTLE_US);
  return median_read(sense, when);
}

static uint16_t read_pressure(void) {
  // X+ low, Y- high: the contact resistance between the plates shows in Z1 (X-) and Z2 (Y+).
  pinMode(PIN_XM, INPUT);
  digitalWrite(PIN_XM, LOW);
  pinMode(PIN_YP, INPUT);
  digitalWrite(PIN_YP, LOW);
  pinMode(PIN_XP, OUTPUT);
  digitalWrite(PIN_XP, LOW);
  pinMode(PIN_YM, OUTPUT);
  digitalWrite(PIN_YM, HIGH);
  delayMicroseconds(SETTLE_US);
  int z1 = analogRead(PIN_XM);
  int z2 = analogRead(PIN_YP);
  int pressure = 1023 - (z2 - z1);
  return pressure < 0 ? 0 : (pressure > 1023 ? 1023 : (uint16_t)pressure);
}

// MPU6050 ------------------------------------------------------------------------

static bool mpu_write(uint8_t reg, uint8_t value) {
  Wire.beginTransmission(MPU_ADDRESS);
  Wire.write(reg);
  Wire.write(value);
  return Wire.endTransmission() == 0;
}

static bool mpu_read(uint8_t reg, uint8_t *data, uint8_t length) {
  Wire.beginTransmission(MPU_ADDRESS);
  Wire.write(reg);
  uint8_t error = Wire.endTransmission(false);
  if (error != 0 || Wire.getWireTimeoutFlag()) {
    Wire.clearWireTimeoutFlag();
    return false;
  }
  uint8_t received = Wire.requestFrom(MPU_ADDRESS, length);
  if (received != length || Wire.getWireTimeoutFlag()) {
    Wire.clearWireTimeoutFlag();
    while (Wire.available()) Wire.read();
    return false;
  }
  for (uint8_t i = 0; i < length; i++) data[i] = Wire.read();
  return true;
}

static void imu_bus_error(void) {
  counters.i2c_errors++;
  fault_flags |= fault_bit(PP_FAULT_IMU_BUS);
  send_fault(PP_FAULT_IMU_BUS, counters.i2c_errors);
}

static bool mpu_start(void) {
  uint8_t who = 0;
  if (!mpu_read(0x75, &who, 1)) {  // WHO_AM_I
    imu_bus_error();
    return false;
  }
  if (who != 0x68) {
    fault_flags |= fault_bit(PP_FAULT_IMU_MISSING);
    send_fault(PP_FAULT_IMU_MISSING, who);
    return false;
  }
  bool ok = mpu_write(0x6B, 0x01)     // PWR_MGMT_1: wake, clock from the X gyro PLL
            && mpu_write(0x1A, 0x03)  // CONFIG: DLPF_CFG 3, 44 Hz accel / 42 Hz gyro
            && mpu_write(0x19, 0x04)  // SMPLRT_DIV: 1 kHz / 5 = 200 Hz
            && mpu_write(0x1B, 0x00)  // GYRO_CONFIG: +-250 deg/s
            && mpu_write(0x1C, 0x00);  // ACCEL_CONFIG: +-2 g
  if (!ok) {
    imu_bus_error();
  } else {
    fault_flags &= ~(fault_bit(PP_FAULT_IMU_BUS) | fault_bit(PP_FAULT_IMU_MISSING));
  }
  return ok;
}

static bool read_imu(pp_sensor *s) {
  if (!imu_ok) {
    if (millis() - imu_retry_ms < IMU_RETRY_MS) return false;
    imu_retry_ms = millis();
    imu_ok = mpu_start();
    if (!imu_ok) return false;
  }
  uint8_t data[14];
  s->imu_time_us = micros();
  if (!mpu_read(0x3B, data, sizeof data)) {  // ACCEL_XOUT_H .. GYRO_ZOUT_L, big-endian
    imu_bus_error();
    imu_ok = false;
    imu_retry_ms = millis();
    return false;
  }
  for (uint8_t i = 0; i < 3; i++) {
    s->accel[i] = (int16_t)((data[2 * i] << 8) | data[2 * i + 1]);
    s->gyro[i] = (int16_t)((data[8 + 2 * i] << 8) | data[9 + 2 * i]);
  }
  return true;
}

// Main loop ----------------------------------------------------------------------

static void sensor_cycle(uint32_t start_us) {
  pp_frame frame;
  frame.type = PP_SENSOR;
  pp_sensor *s = &frame.u.sensor;
  memset(s, 0, sizeof *s);
  s->x_raw = read_axis(PIN_XP, PIN_XM, PIN_YP, PIN_YM, &s->x_time_us);
  while ((int32_t)(micros() - (start_us + X_TO_Y_US)) < 0) receive();  // Y starts 1 ms after the cycle
  s->y_raw = read_axis(PIN_YP, PIN_YM, PIN_XP, PIN_XM, &s->y_time_us);
  receive();  // between the steps too: commands wait less, the 64-byte buffer holds more of a burst
  s->pressure_raw = read_pressure();
  s->flags = s->pressure_raw >= touch_threshold ? PP_FLAG_TOUCHING : 0;
  receive();
  if (read_imu(s)) s->flags |= PP_FLAG_IMU_VALID;
  if (timed_out) s->flags |= PP_FLAG_COMMAND_TIMEOUT;
  s->command_sequence = command_sequence;
  send(&frame);
}

// A hang: the watchdog interrupt comes first (WDIE and WDE both set), puts the valves
// to neutral at once and leaves the marker; executing it switches the watchdog to
// reset mode, so the reset follows one period later. With interrupts off the
// interrupt cannot run: still pending at the next time-out, it resets the chip then.
ISR(WDT_vect) {
  set_marker(MARKER_WATCHDOG);
  set_valves(NEUTRAL_MV, NEUTRAL_MV);
  for (;;) {
  }
}

static void watchdog_start(void) {
  cli();
  wdt_reset();
  WDTCSR = _BV(WDCE) | _BV(WDE);
  WDTCSR = _BV(WDIE) | _BV(WDE) | WATCHDOG_PRESCALER;
  sei();
}

void setup() {
  valves_start_neutral();
  Serial.begin(BAUD);
  // A delimiter first: whatever half frame the host holds from before the reset ends
  // here, and HELLO arrives whole.
  Serial.write((uint8_t)0);
  boot_cause = infer_reset_cause();
  set_marker(MARKER_RUNNING);
  send_hello(true);  // first, so that the host hears any fault that follows
  Wire.begin();
  Wire.setClock(400000);
  Wire.setWireTimeout(WIRE_TIMEOUT_US, true);
  imu_ok = mpu_start();
  imu_retry_ms = millis();
  next_cycle_us = micros();
  next_status_ms = millis() + STATUS_PERIOD_MS;
  watchdog_start();  // the loop takes ~3 ms; a hang resets the board (valves neutral)
}

// HELLO and STATUS go between sensor cycles when the transmit buffer has room, one
// of them a cycle at most, STATUS first (SENSOR + one answer = 76 bytes per 5 ms, 61 %
// of the line), so requests can neither outrun the line nor block the loop.
static void answer_host(void) {
  if ((int32_t)(millis() - next_status_ms) >= 0) status_requested = true;
  if (!may_answer) return;
  if (status_requested) {
    if (!send_status(false)) return;
    status_requested = false;
    next_status_ms = millis() + STATUS_PERIOD_MS;
    may_answer = false;
  } else if (hello_requested && send_hello(false)) {
    hello_requested = false;
    may_answer = false;
  }
}

void loop() {
  wdt_reset();
  receive();
  command_watchdog();
  answer_host();
  uint32_t now = micros();
  if ((int32_t)(now - next_cycle_us) < 0) return;
  uint32_t late = now - next_cycle_us;
  if (late > SENSOR_PERIOD_US) {
    counters.loop_overruns++;
    send_fault(PP_FAULT_LOOP_OVERRUN, late > 0xFFFF ? 0xFFFF : (uint16_t)late);
    next_cycle_us = now;
  }
  next_cycle_us += SENSOR_PERIOD_US;
  rx_budget = RX_BYTES_PER_CYCLE;
  sensor_cycle(now);
  may_answer = true;
}
