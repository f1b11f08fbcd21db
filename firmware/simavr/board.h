/* The simulated pamplate rig around the ATmega2560 (docs/firmware.md): the parts that
 * board.c wires to simavr. Units: volts as millivolts where simavr wants them, ohms,
 * microseconds of simulated time. */
#ifndef PAMPLATE_BOARD_H
#define PAMPLATE_BOARD_H

#include <stdint.h>

#include "sim_avr.h"

/* 4-wire resistive touchscreen on A0..A3 (PF0..PF3: X+, X-, Y+, Y-). */
typedef struct {
  double x_ohm, y_ohm;       /* plate resistances end to end */
  double pullup_ohm;         /* the AVR's input pull-up */
  double settle_tau_us;      /* RC time constant of the plates and their wiring */
  double xf, yf;             /* contact point: fraction from X- to X+, from Y- to Y+ */
  double contact_ohm;        /* between the plates at the contact; <= 0: nothing touches */
  uint8_t config;            /* DDRF/PORTF of the four pins, packed, at the last change */
  avr_cycle_count_t changed; /* cycle of that change */
  double start_mv[4], target_mv[4]; /* pin voltages at the change, and where they settle */
  /* conversion log (for the tests): channel, cycles since the drive changed, mV */
  struct { avr_cycle_count_t cycle; uint8_t channel, config; uint32_t since_change; uint16_t mv; } log[1024];
  unsigned log_count, log_lost;
  avr_t *avr;
} touchscreen_t;

void touchscreen_attach(touchscreen_t *t, avr_t *avr);
/* After each instruction: notes a change of the plate drive (DDRF/PORTF) at that cycle. */
void touchscreen_poll(touchscreen_t *t);
/* The settled voltage of each pin for a drive configuration (also what the tests expect). */
void touchscreen_solve(const touchscreen_t *t, uint8_t config, double mv[4]);

/* MPU6050 on TWI at 0x68. */
typedef struct {
  int present;
  uint8_t reg[128];
  uint8_t pointer;   /* register address for the next read/write */
  int selected, index;
  int16_t accel[3], gyro[3]; /* raw samples the model publishes once awake */
  unsigned transactions;
  avr_irq_t *irq;    /* [0] to the AVR's TWI input, [1] from its output */
} mpu6050_t;

void mpu6050_attach(mpu6050_t *m, avr_t *avr);
void mpu6050_power(mpu6050_t *m, int present); /* plug/unplug: a replugged chip starts from its reset values */

#endif
