#!/usr/bin/env bash
# What the test suite needs besides the Python venv: a large enough UDP receive buffer, and
# Debian packages: the AVR toolchain and
# the Arduino core that tests/test_firmware_compile.py builds the firmware with, and
# simavr's library that the firmware-in-the-loop harness (firmware/simavr) links.
# Idempotent: does nothing when the tools are there; as root with apt-get it installs
# what is missing (one `apt-get update`), otherwise it prints the command and fails.
set -euo pipefail

packages=(make gcc-avr binutils-avr avr-libc arduino-core-avr gcc pkg-config simavr libsimavr-dev libsimavrparts1 libelf-dev)
core=/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h

# The DDS receive buffer that config/fastdds_loopback.xml asks for (pamplate_runtime.dds):
# the kernel caps it at net.core.rmem_max, and the stalled-recorder test needs all of it.
receive_buffer=4194304
if (( $(cat /proc/sys/net/core/rmem_max) < receive_buffer )); then
  if [[ $(id -u) -eq 0 ]]; then
    echo "pamplate: raising net.core.rmem_max to $receive_buffer B (DDS receive buffers)" >&2
    sysctl -q -w net.core.rmem_max=$receive_buffer
  else
    echo "pamplate: the tests need: sudo sysctl -w net.core.rmem_max=$receive_buffer" >&2
    exit 1
  fi
fi

missing=()
command -v make >/dev/null || missing+=(make)
command -v avr-g++ >/dev/null || missing+=(gcc-avr)
command -v avr-objcopy >/dev/null || missing+=(binutils-avr)
[[ -f /usr/lib/avr/include/avr/io.h ]] || missing+=(avr-libc)
[[ -f $core ]] || missing+=(arduino-core-avr)
command -v cc >/dev/null || missing+=(gcc)
command -v pkg-config >/dev/null || missing+=(pkg-config)
command -v simavr >/dev/null || missing+=(simavr)
[[ -f /usr/include/simavr/sim_avr.h ]] || missing+=(libsimavr-dev)
compgen -G "/usr/lib/*/libsimavrparts.so.1" >/dev/null || missing+=(libsimavrparts1)
[[ -f /usr/include/libelf.h ]] || missing+=(libelf-dev)
((${#missing[@]})) || exit 0

if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
  echo "pamplate: installing ${missing[*]} (firmware compile and simulator tests)" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq --no-install-recommends "${packages[@]}" >&2
else
  echo "pamplate: the firmware tests need: sudo apt-get install ${packages[*]}" >&2
  exit 1
fi
