/* pamplate_board: the pamplate firmware's ELF run by simavr as an ATmega2560 at 16 MHz
 * on a simulated rig (docs/firmware.md). UART0 at 250000 bit/s, the touchscreen
 * (touchscreen.c), the MPU6050 (mpu6050.c), the two valve PWM pins measured.
 *
 *   pamplate_board FIRMWARE.elf [--bootloader HEX] [--no-imu] --lockstep
 *   pamplate_board FIRMWARE.elf [--bootloader HEX] [--no-imu] --pty LINK
 *
 * --lockstep: simulated time only advances on "run US"; the UART bytes the firmware
 * sent come back in the reply. --pty: real-time paced, UART0 on a pseudo-terminal
 * at LINK; opening it resets the board as the Mega's DTR line does. Both take one
 * command a line on stdin and answer one line on stdout (board_commands below). */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <termios.h>
#include <time.h>
#include <unistd.h>

#include "avr_ioport.h"
#include "avr_uart.h"
#include "board.h"
#include "sim_elf.h"
#include "sim_hex.h"

enum {
  FREQUENCY = 16000000,
  CYCLES_PER_BYTE = FREQUENCY / 25000, /* 250000 bit/s, 10 bits a byte */
  MCUSR = 0x54, WDTCSR = 0x60, SRAM_START = 0x200,
  PORF = 1, EXTRF = 2, WDRF = 8, WDIF = 0x80, WDIE = 0x40, WDE = 0x08,
  HANG_LOOP = 0x3D000, /* unused flash, below the bootloader section */
  QUEUE = 1 << 16,
};

typedef struct {
  avr_t *avr;
  touchscreen_t touch;
  mpu6050_t mpu;
  avr_io_t reset_hook;
  uint64_t base, pre_reset; /* simulated cycles before the last reset (simavr restarts at 0) */
  unsigned resets;
  int reset_seen;
  uint64_t wdif_since;   /* cycle the watchdog interrupt went pending, 0 if not */
  uint8_t rx[QUEUE];     /* host -> board bytes waiting for the line */
  unsigned rx_head, rx_tail, rx_dropped;
  uint64_t next_rx;
  int xoff;
  uint8_t tx[QUEUE];     /* board -> host bytes not yet delivered */
  unsigned tx_len, tx_dropped;
  uint64_t tx_first;     /* cycle of the first byte in tx */
  struct { int level; uint64_t since, high, window; } pwm[2]; /* OC1A (PB5), OC1B (PB6) */
  int pty, hup;          /* --pty: the master, and whether no one has the slave open */
  char link[256];
} board_t;

static uint64_t now(const board_t *b) { return b->base + b->avr->cycle; }

/* UART ------------------------------------------------------------------------ */

static void on_uart_out(avr_irq_t *irq, uint32_t value, void *param) {
  (void)irq;
  board_t *b = param;
  if (b->tx_len == 0) b->tx_first = now(b);
  if (b->tx_len < QUEUE) b->tx[b->tx_len++] = (uint8_t)value;
  else b->tx_dropped++;
}

static void on_xon(avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; ((board_t *)param)->xoff = 0; }
static void on_xoff(avr_irq_t *irq, uint32_t value, void *param) { (void)irq; (void)value; ((board_t *)param)->xoff = 1; }

static void queue_rx(board_t *b, const uint8_t *data, unsigned n) {
  for (unsigned i = 0; i < n; i++) {
    if (b->rx_tail - b->rx_head >= QUEUE) { b->rx_dropped++; continue; }
    b->rx[b->rx_tail++ % QUEUE] = data[i];
  }
}

/* One byte onto the line every byte time, as the USB-serial chip sends them. */
static void feed_rx(board_t *b) {
  if (b->rx_head == b->rx_tail || b->xoff || now(b) < b->next_rx) return;
  avr_raise_irq(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT), b->rx[b->rx_head++ % QUEUE]);
  b->next_rx = now(b) + CYCLES_PER_BYTE;
}

/* PWM pins ---------------------------------------------------------------------- */

static void pwm_account(board_t *b, int i) {
  uint64_t t = now(b);
  if (b->pwm[i].level) b->pwm[i].high += t - b->pwm[i].since;
  b->pwm[i].window += t - b->pwm[i].since;
  b->pwm[i].since = t;
}

static void on_pwm_pin(avr_irq_t *irq, uint32_t value, void *param) {
  board_t *b = param;
  int i = irq->irq == 5 ? 0 : 1;
  pwm_account(b, i);
  b->pwm[i].level = value != 0;
}

/* Resets ------------------------------------------------------------------------- */

static void on_reset(avr_io_t *io) {
  board_t *b = io->avr->custom.data;
  memset(b->avr->flash + HANG_LOOP, 0xFF, 4); /* the injected hang is gone: erased flash again */
  b->pre_reset = b->avr->cycle;
  b->reset_seen = 1;
  b->resets++;
}

static void after_reset(board_t *b) {
  if (!b->reset_seen) return;
  b->reset_seen = 0;
  if (b->avr->cycle < b->pre_reset) b->base += b->pre_reset;
}

static void power_on(board_t *b) {
  /* SRAM holds random bits at power-on (so a RAM marker cannot pass for a warm reset) */
  for (unsigned a = SRAM_START; a <= b->avr->ramend; a++) b->avr->data[a] = (uint8_t)random();
  avr_reset(b->avr);
  after_reset(b);
  b->avr->data[MCUSR] = PORF;
}

static void external_reset(board_t *b) {
  avr_reset(b->avr);
  after_reset(b);
  b->avr->data[MCUSR] |= EXTRF;
  b->rx_head = b->rx_tail; /* bytes still in the USB chip are lost */
}

/* The datasheet's "interrupt and system reset" mode: a watchdog interrupt still
 * pending at the next time-out resets the chip. simavr 1.6 raises the interrupt again
 * instead, so a hang with interrupts off would never reset: the harness does it. */
static void watchdog_second_timeout(board_t *b) {
  uint8_t wdtcsr = b->avr->data[WDTCSR];
  if (!(wdtcsr & WDIF) || !(wdtcsr & WDIE) || !(wdtcsr & WDE)) {
    b->wdif_since = 0;
    return;
  }
  if (!b->wdif_since) b->wdif_since = now(b);
  unsigned prescaler = (wdtcsr & 0x07) | ((wdtcsr & 0x20) >> 2);
  uint64_t period = (uint64_t)(2048u << prescaler) * FREQUENCY / 128000;
  if (now(b) - b->wdif_since < period) return;
  b->wdif_since = 0;
  avr_reset(b->avr);
  after_reset(b);
  b->avr->data[MCUSR] |= WDRF;
}

/* A hang: the CPU stuck in a loop (nop; rjmp .-4), with interrupts off or left on. */
static void hang(board_t *b, int interrupts) {
  b->avr->flash[HANG_LOOP] = 0x00;
  b->avr->flash[HANG_LOOP + 1] = 0x00;
  b->avr->flash[HANG_LOOP + 2] = 0xFE;
  b->avr->flash[HANG_LOOP + 3] = 0xCF;
  b->avr->sreg[S_I] = interrupts != 0;
  b->avr->pc = HANG_LOOP;
}

/* Running -------------------------------------------------------------------------- */

static int run_until(board_t *b, uint64_t until) {
  while (now(b) < until) {
    feed_rx(b);
    int state = avr_run(b->avr);
    after_reset(b);
    touchscreen_poll(&b->touch);
    watchdog_second_timeout(b);
    if (state == cpu_Done || state == cpu_Crashed) {
      fprintf(stderr, "pamplate_board: the CPU stopped (state %d) at pc 0x%05x\n", state, b->avr->pc);
      return -1;
    }
  }
  return 0;
}

static void hex(FILE *out, const uint8_t *data, unsigned n) {
  if (!n) fputc('-', out);
  for (unsigned i = 0; i < n; i++) fprintf(out, "%02x", data[i]);
}

static unsigned unhex(const char *s, uint8_t *out, unsigned capacity) {
  unsigned n = 0, v;
  while (n < capacity && sscanf(s, "%2x", &v) == 1) {
    out[n++] = (uint8_t)v;
    s += 2;
  }
  return n;
}

/* One command line; the answer is one line on stdout. Returns 0 to stop. */
static int board_command(board_t *b, char *line, int lockstep) {
  char word[16] = "";
  double a[6] = {0};
  int n = sscanf(line, "%15s %lf %lf %lf %lf %lf %lf", word, a, a + 1, a + 2, a + 3, a + 4, a + 5) - 1;
  if (!strcmp(word, "run") && lockstep && n == 1) {
    int ok = run_until(b, now(b) + (uint64_t)(a[0] * (FREQUENCY / 1000000)));
    printf("%s t_us=%.3f resets=%u first_us=%.3f out=", ok ? "error" : "ok", now(b) / 16.0, b->resets,
           b->tx_len ? b->tx_first / 16.0 : -1.0);
    hex(stdout, b->tx, b->tx_len);
    b->tx_len = 0;
    putchar('\n');
  } else if (!strcmp(word, "send")) {
    static uint8_t data[QUEUE];
    char *p = strchr(line, ' ');
    queue_rx(b, data, p ? unhex(p + 1, data, sizeof data) : 0);
    printf("ok queued=%u dropped=%u\n", b->rx_tail - b->rx_head, b->rx_dropped);
  } else if (!strcmp(word, "touch") && n == 3) {
    b->touch.xf = a[0];
    b->touch.yf = a[1];
    b->touch.contact_ohm = a[2];
    b->touch.config = 0xFF; /* the contact moved: re-solve at the next hook */
    printf("ok\n");
  } else if (!strcmp(word, "imu") && n == 0) {
    printf("ok present=%d pwr_mgmt_1=%u config=%u smplrt_div=%u gyro_config=%u accel_config=%u transactions=%u\n",
           b->mpu.present, b->mpu.reg[0x6B], b->mpu.reg[0x1A], b->mpu.reg[0x19], b->mpu.reg[0x1B],
           b->mpu.reg[0x1C], b->mpu.transactions);
  } else if (!strcmp(word, "plug") || !strcmp(word, "unplug")) {
    mpu6050_power(&b->mpu, word[0] == 'p');
    printf("ok\n");
  } else if (!strcmp(word, "mpu") && n == 6) {
    for (int i = 0; i < 3; i++) {
      b->mpu.accel[i] = (int16_t)a[i];
      b->mpu.gyro[i] = (int16_t)a[3 + i];
    }
    printf("ok\n");
  } else if (!strcmp(word, "pwm")) {
    printf("ok ocr1a=%u ocr1b=%u icr1=%u", b->avr->data[0x88] | b->avr->data[0x89] << 8,
           b->avr->data[0x8A] | b->avr->data[0x8B] << 8, b->avr->data[0x86] | b->avr->data[0x87] << 8);
    for (int i = 0; i < 2; i++) {
      pwm_account(b, i);
      printf(" duty_%c=%.6f", 'a' + i, b->pwm[i].window ? (double)b->pwm[i].high / b->pwm[i].window : -1.0);
      b->pwm[i].high = b->pwm[i].window = 0;
    }
    printf(" ddrb=%u\n", b->avr->data[0x24]);
  } else if (!strcmp(word, "adc")) {
    printf("ok lost=%u log=", b->touch.log_lost);
    for (unsigned i = 0; i < b->touch.log_count; i++)
      printf("%s%.3f:%u:%u:%.3f:%u", i ? "," : "", (b->base + b->touch.log[i].cycle) / 16.0, b->touch.log[i].channel,
             b->touch.log[i].config, b->touch.log[i].since_change / 16.0, b->touch.log[i].mv);
    if (!b->touch.log_count) putchar('-');
    b->touch.log_count = b->touch.log_lost = 0;
    putchar('\n');
  } else if (!strcmp(word, "peek") && n == 1) {
    printf("ok %u\n", b->avr->data[(unsigned)a[0] & 0xFFFF]);
  } else if (!strcmp(word, "cpu")) {
    printf("ok pc=0x%05x interrupts=%d state=%d\n", b->avr->pc, b->avr->sreg[S_I], b->avr->state);
  } else if (!strcmp(word, "reset")) {
    external_reset(b);
    printf("ok\n");
  } else if (!strcmp(word, "power")) {
    power_on(b);
    printf("ok\n");
  } else if (!strcmp(word, "hang") && n <= 1) {
    hang(b, n == 1 && a[0] != 0);
    printf("ok\n");
  } else if (!strcmp(word, "quit")) {
    printf("ok\n");
    return 0;
  } else {
    printf("error unknown command: %s", line);
  }
  fflush(stdout);
  return 1;
}

static void run_lockstep(board_t *b) {
  char line[2 * QUEUE + 64];
  while (fgets(line, sizeof line, stdin))
    if (!board_command(b, line, 1)) return;
}

/* --pty ----------------------------------------------------------------------------- */

static int open_pty(board_t *b) {
  int master = posix_openpt(O_RDWR | O_NOCTTY | O_NONBLOCK);
  if (master < 0 || grantpt(master) || unlockpt(master)) return -1;
  const char *name = ptsname(master);
  int slave = open(name, O_RDWR | O_NOCTTY);
  struct termios raw;
  tcgetattr(slave, &raw);
  cfmakeraw(&raw);
  tcsetattr(slave, TCSANOW, &raw); /* no echo or line editing before the host sets its own */
  close(slave);
  char tmp[300];
  snprintf(tmp, sizeof tmp, "%s.tmp", b->link);
  unlink(tmp);
  if (symlink(name, tmp) || rename(tmp, b->link)) return -1;
  b->pty = master;
  b->hup = 1;
  fprintf(stderr, "pamplate_board: UART0 on %s -> %s\n", b->link, name);
  return 0;
}

static double wall_us(void) {
  struct timespec t;
  clock_gettime(CLOCK_MONOTONIC, &t);
  return t.tv_sec * 1e6 + t.tv_nsec / 1e3;
}

/* Exchange bytes with the pty; a host opening it resets the board (DTR). */
static void service_pty(board_t *b) {
  struct pollfd p = {.fd = b->pty, .events = POLLIN};
  poll(&p, 1, 0);
  int hup = (p.revents & POLLHUP) != 0;
  if (b->hup && !hup) {
    fprintf(stderr, "pamplate_board: port opened: reset\n");
    external_reset(b);
  }
  b->hup = hup;
  uint8_t data[4096];
  ssize_t n;
  while (!hup && (n = read(b->pty, data, sizeof data)) > 0) queue_rx(b, data, (unsigned)n);
  if (hup) {
    b->tx_len = 0; /* nobody listening: the bytes are lost */
  } else if (b->tx_len) {
    n = write(b->pty, b->tx, b->tx_len);
    if (n > 0) {
      memmove(b->tx, b->tx + n, b->tx_len - (unsigned)n);
      b->tx_len -= (unsigned)n;
    }
  }
}

static void run_pty(board_t *b) {
  if (open_pty(b)) {
    perror("pamplate_board: pty");
    return;
  }
  fcntl(0, F_SETFL, fcntl(0, F_GETFL) | O_NONBLOCK);
  char line[2 * QUEUE + 64];
  unsigned used = 0;
  double start = wall_us();
  uint64_t start_cycle = now(b);
  for (;;) {
    if (run_until(b, now(b) + FREQUENCY / 2000)) return; /* 0.5 ms slices */
    service_pty(b);
    ssize_t n = read(0, line + used, sizeof line - 1 - used);
    if (n == 0) return; /* stdin closed: quit */
    if (n > 0) used += (unsigned)n;
    char *end;
    while ((end = memchr(line, '\n', used))) {
      *end = 0;
      if (!strncmp(line, "unplug-usb", 10)) { /* the cable pulled: port and power gone */
        close(b->pty);
        unlink(b->link);
        printf("ok\n");
        fflush(stdout);
        usleep((useconds_t)(atof(line + 10) * 1e6));
        power_on(b);
        if (open_pty(b)) return;
        start = wall_us();
        start_cycle = now(b);
      } else if (!board_command(b, line, 0)) {
        return;
      }
      used -= (unsigned)(end + 1 - line);
      memmove(line, end + 1, used);
    }
    double ahead = (now(b) - start_cycle) / 16.0 - (wall_us() - start);
    if (ahead > 0) usleep((useconds_t)ahead);
    else if (ahead < -100000) { start = wall_us(); start_cycle = now(b); } /* too slow: give up catching up */
  }
}

/* Set-up ------------------------------------------------------------------------------- */

static int load_bootloader(board_t *b, const char *path) {
  ihex_chunk_p chunks;
  int count = read_ihex_chunks(path, &chunks);
  if (count <= 0) return -1;
  for (int i = 0; i < count; i++) memcpy(b->avr->flash + chunks[i].baseaddr, chunks[i].data, chunks[i].size);
  b->avr->reset_pc = chunks[0].baseaddr; /* BOOTRST fuse programmed, as on the Mega */
  free_ihex_chunks(chunks);
  return 0;
}

/* simavr's messages go to stderr: stdout carries the command answers. */
static void log_to_stderr(avr_t *avr, const int level, const char *format, va_list ap) {
  if (!avr || avr->log >= level) vfprintf(stderr, format, ap);
}

static void no_sleep(avr_t *avr, avr_cycle_count_t how_long) { (void)avr; (void)how_long; }

int main(int argc, char **argv) {
  static board_t board;
  board_t *b = &board;
  const char *elf = NULL, *bootloader = NULL;
  int lockstep = 0, imu = 1;
  for (int i = 1; i < argc; i++) {
    if (!strcmp(argv[i], "--lockstep")) lockstep = 1;
    else if (!strcmp(argv[i], "--no-imu")) imu = 0;
    else if (!strcmp(argv[i], "--bootloader") && i + 1 < argc) bootloader = argv[++i];
    else if (!strcmp(argv[i], "--pty") && i + 1 < argc) snprintf(b->link, sizeof b->link, "%s", argv[++i]);
    else if (!elf && argv[i][0] != '-') elf = argv[i];
    else elf = NULL, i = argc;
  }
  if (!elf || (lockstep == !!b->link[0])) {
    fprintf(stderr, "usage: %s FIRMWARE.elf [--bootloader HEX] [--no-imu] (--lockstep | --pty LINK)\n", argv[0]);
    return 2;
  }
  avr_global_logger_set(log_to_stderr);
  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof firmware);
  if (elf_read_firmware(elf, &firmware)) {
    fprintf(stderr, "pamplate_board: cannot read %s\n", elf);
    return 2;
  }
  b->avr = avr_make_mcu_by_name("atmega2560");
  avr_init(b->avr);
  b->avr->frequency = FREQUENCY;
  b->avr->vcc = b->avr->avcc = b->avr->aref = 5000;
  b->avr->log = LOG_ERROR;
  b->avr->sleep = no_sleep; /* the firmware never sleeps; time is ours to pace */
  b->avr->custom.data = b;
  avr_load_firmware(b->avr, &firmware);
  if (bootloader && load_bootloader(b, bootloader)) {
    fprintf(stderr, "pamplate_board: cannot read %s\n", bootloader);
    return 2;
  }
  uint32_t flags = 0;
  avr_ioctl(b->avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags); /* no console echo, no poll sleeping */
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT), on_uart_out, b);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON), on_xon, b);
  avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF), on_xoff, b);
  for (int pin = 5; pin <= 6; pin++)
    avr_irq_register_notify(avr_io_getirq(b->avr, AVR_IOCTL_IOPORT_GETIRQ('B'), pin), on_pwm_pin, b);
  b->touch = (touchscreen_t){.x_ohm = 600, .y_ohm = 400, .pullup_ohm = 35000, .settle_tau_us = 10,
                             .xf = 0.5, .yf = 0.5, .contact_ohm = -1};
  touchscreen_attach(&b->touch, b->avr);
  mpu6050_attach(&b->mpu, b->avr);
  mpu6050_power(&b->mpu, imu);
  b->reset_hook.kind = "pamplate";
  b->reset_hook.reset = on_reset;
  avr_register_io(b->avr, &b->reset_hook);
  srandom(1);
  power_on(b);
  if (lockstep) run_lockstep(b);
  else run_pty(b);
  if (b->link[0]) unlink(b->link);
  return 0;
}
