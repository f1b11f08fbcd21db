/* An MPU6050 on the TWI bus at 0x68: WHO_AM_I, the configuration registers the
 * firmware writes, and the 14 data bytes (accel, temperature, gyro, big-endian) with
 * an auto-incrementing register pointer. Asleep after power-up (PWR_MGMT_1 = 0x40)
 * the data registers read 0, as on the chip (temperature always reads 0: 36.53 degC). Unplugged, it acknowledges nothing. */
#include <string.h>

#include "avr_twi.h"
#include "board.h"

enum { ADDRESS = 0x68, ACCEL_XOUT_H = 0x3B, GYRO_XOUT_H = 0x43, PWR_MGMT_1 = 0x6B, WHO_AM_I = 0x75 };

static void put16(uint8_t *p, int16_t v) {
  p[0] = (uint8_t)((uint16_t)v >> 8);
  p[1] = (uint8_t)v;
}

static uint8_t read_register(mpu6050_t *m, uint8_t reg) {
  int awake = !(m->reg[PWR_MGMT_1] & 0x40);
  if (reg >= ACCEL_XOUT_H && reg < ACCEL_XOUT_H + 14) {
    uint8_t data[14] = {0};
    if (awake) {
      for (int i = 0; i < 3; i++) {
        put16(data + 2 * i, m->accel[i]);
        put16(data + 8 + 2 * i, m->gyro[i]);
      }
    }
    return data[reg - ACCEL_XOUT_H];
  }
  return m->reg[reg & 0x7F];
}

static void on_bus(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  mpu6050_t *m = param;
  avr_twi_msg_irq_t v = {.u.v = value};
  if (v.u.twi.msg & TWI_COND_STOP) m->selected = 0;
  if (v.u.twi.msg & TWI_COND_START) {
    m->selected = m->present && (v.u.twi.addr >> 1) == ADDRESS;
    m->index = 0;
    if (m->selected) {
      m->transactions++;
      avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    }
  }
  if (!m->selected) return;
  if (v.u.twi.msg & TWI_COND_WRITE) {
    avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_ACK, v.u.twi.addr, 1));
    if (m->index++ == 0) {
      m->pointer = v.u.twi.data & 0x7F;
    } else {
      if (m->pointer != WHO_AM_I) m->reg[m->pointer] = v.u.twi.data;
      m->pointer = (m->pointer + 1) & 0x7F;
    }
  }
  if (v.u.twi.msg & TWI_COND_READ) {
    uint8_t data = read_register(m, m->pointer);
    m->pointer = (m->pointer + 1) & 0x7F;
    avr_raise_irq(m->irq + TWI_IRQ_INPUT, avr_twi_irq_msg(TWI_COND_READ, v.u.twi.addr, data));
  }
}

void mpu6050_power(mpu6050_t *m, int present) {
  if (present && !m->present) {
    memset(m->reg, 0, sizeof m->reg);
    m->reg[PWR_MGMT_1] = 0x40;
    m->reg[WHO_AM_I] = ADDRESS;
    m->pointer = 0;
  }
  m->present = present;
  m->selected = 0;
}

static const char *irq_names[2] = {"8>mpu6050.out", "32<mpu6050.in"};

void mpu6050_attach(mpu6050_t *m, avr_t *avr) {
  m->irq = avr_alloc_irq(&avr->irq_pool, 0, 2, irq_names);
  avr_irq_register_notify(m->irq + TWI_IRQ_OUTPUT, on_bus, m);
  avr_connect_irq(m->irq + TWI_IRQ_INPUT, avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_INPUT));
  avr_connect_irq(avr_io_getirq(avr, AVR_IOCTL_TWI_GETIRQ(0), TWI_IRQ_OUTPUT), m->irq + TWI_IRQ_OUTPUT);
}
