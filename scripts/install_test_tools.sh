#!/usr/bin/env bash
# Debian packages the test suite needs besides the Python venv: the AVR toolchain and
# the Arduino core that tests/test_firmware_compile.py builds the firmware with.
# Idempotent: does nothing when the tools are there; as root with apt-get it installs
# what is missing (one `apt-get update`), otherwise it prints the command and fails.
set -euo pipefail

packages=(make gcc-avr binutils-avr avr-libc arduino-core-avr)
core=/usr/share/arduino/hardware/arduino/avr/cores/arduino/Arduino.h

missing=()
command -v make >/dev/null || missing+=(make)
command -v avr-g++ >/dev/null || missing+=(gcc-avr)
command -v avr-objcopy >/dev/null || missing+=(binutils-avr)
[[ -f /usr/lib/avr/include/avr/io.h ]] || missing+=(avr-libc)
[[ -f $core ]] || missing+=(arduino-core-avr)
((${#missing[@]})) || exit 0

if [[ $(id -u) -eq 0 ]] && command -v apt-get >/dev/null; then
  echo "pamplate: installing ${missing[*]} (firmware compile test)" >&2
  export DEBIAN_FRONTEND=noninteractive
  apt-get update -qq >&2
  apt-get install -y -qq --no-install-recommends "${packages[@]}" >&2
else
  echo "pamplate: the firmware test needs: sudo apt-get install ${packages[*]}" >&2
  exit 1
fi
