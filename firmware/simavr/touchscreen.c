/* The 4-wire resistive touchscreen as a resistor network: each ADC conversion is
 * answered from how the firmware drives PF0..PF3 at that instant (outputs high/low,
 * inputs with or without pull-up), with a first-order settling after each change of
 * the drive, so the firmware's settling delay and X-then-Y order are exercised. */
#include <math.h>
#include <string.h>

#include "avr_adc.h"
#include "board.h"

enum { XP, XM, YP, YM, XC, YC, NODES };
static const double VCC_MV = 5000.0;
static const double LEAK_SIEMENS = 1e-8; /* 100 Mohm ADC input / board leakage to ground */
static const double MIN_OHM = 1e-3;

static void add_conductance(double g[NODES][NODES], int a, int b, double ohm) {
  double s = 1.0 / (ohm < MIN_OHM ? MIN_OHM : ohm);
  g[a][a] += s;
  g[b][b] += s;
  g[a][b] -= s;
  g[b][a] -= s;
}

void touchscreen_solve(const touchscreen_t *t, uint8_t config, double mv[4]) {
  double g[NODES][NODES] = {{0}}, rhs[NODES] = {0};
  add_conductance(g, XP, XC, t->x_ohm * (1 - t->xf));
  add_conductance(g, XM, XC, t->x_ohm * t->xf);
  add_conductance(g, YP, YC, t->y_ohm * (1 - t->yf));
  add_conductance(g, YM, YC, t->y_ohm * t->yf);
  if (t->contact_ohm > 0) add_conductance(g, XC, YC, t->contact_ohm);
  for (int pin = 0; pin < 4; pin++) {
    int output = (config >> pin) & 1, high = (config >> (pin + 4)) & 1;
    if (output) { /* a driven pin: the row becomes v = 0 or 5 V */
      memset(g[pin], 0, sizeof g[pin]);
      g[pin][pin] = 1;
      rhs[pin] = high ? VCC_MV : 0;
      continue;
    }
    g[pin][pin] += LEAK_SIEMENS;
    if (high) { /* input with the pull-up on */
      g[pin][pin] += 1.0 / t->pullup_ohm;
      rhs[pin] += VCC_MV / t->pullup_ohm;
    }
  }
  for (int c = 0; c < NODES; c++) { /* Gaussian elimination with partial pivoting */
    int best = c;
    for (int r = c + 1; r < NODES; r++)
      if (fabs(g[r][c]) > fabs(g[best][c])) best = r;
    for (int k = 0; k < NODES; k++) {
      double tmp = g[c][k]; g[c][k] = g[best][k]; g[best][k] = tmp;
    }
    double tmp = rhs[c]; rhs[c] = rhs[best]; rhs[best] = tmp;
    for (int r = c + 1; r < NODES; r++) {
      double f = g[r][c] / g[c][c];
      for (int k = c; k < NODES; k++) g[r][k] -= f * g[c][k];
      rhs[r] -= f * rhs[c];
    }
  }
  double v[NODES];
  for (int r = NODES - 1; r >= 0; r--) {
    double sum = rhs[r];
    for (int k = r + 1; k < NODES; k++) sum -= g[r][k] * v[k];
    v[r] = sum / g[r][r];
  }
  memcpy(mv, v, 4 * sizeof(double));
}

static double pin_mv(const touchscreen_t *t, int pin, avr_cycle_count_t now) {
  double dt_us = (double)(now - t->changed) / 16.0;
  return t->target_mv[pin] + (t->start_mv[pin] - t->target_mv[pin]) * exp(-dt_us / t->settle_tau_us);
}

static void drive_changed(touchscreen_t *t) {
  uint8_t ddr = t->avr->data[0x30], port = t->avr->data[0x31]; /* DDRF, PORTF */
  uint8_t config = (uint8_t)((ddr & 0x0F) | ((port & 0x0F) << 4));
  if (config == t->config) return;
  avr_cycle_count_t now = t->avr->cycle;
  for (int pin = 0; pin < 4; pin++) t->start_mv[pin] = pin_mv(t, pin, now);
  t->config = config;
  t->changed = now;
  touchscreen_solve(t, config, t->target_mv);
}

void touchscreen_poll(touchscreen_t *t) {
  if ((uint8_t)((t->avr->data[0x30] & 0x0F) | ((t->avr->data[0x31] & 0x0F) << 4)) != t->config) drive_changed(t);
}

static void on_conversion(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  touchscreen_t *t = param;
  union { avr_adc_mux_t mux; uint32_t v; } e = {.v = value};
  unsigned channel = e.mux.src;
  if (e.mux.kind != ADC_MUX_SINGLE || channel > 3) return;
  uint16_t mv = (uint16_t)lround(pin_mv(t, (int)channel, t->avr->cycle));
  avr_raise_irq(avr_io_getirq(t->avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel), mv);
  if (t->log_count < sizeof t->log / sizeof t->log[0]) {
    t->log[t->log_count].cycle = t->avr->cycle;
    t->log[t->log_count].channel = (uint8_t)channel;
    t->log[t->log_count].config = t->config;
    t->log[t->log_count].since_change = (uint32_t)(t->avr->cycle - t->changed);
    t->log[t->log_count].mv = mv;
    t->log_count++;
  } else {
    t->log_lost++;
  }
}

void touchscreen_attach(touchscreen_t *t, avr_t *avr) {
  t->avr = avr;
  t->config = 0xFF; /* unknown: the first hook computes it */
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER), on_conversion, t);
  drive_changed(t);
}
