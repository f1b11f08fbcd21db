"""The firmware builds for the ATmega2560 with Debian's AVR toolchain and Arduino core
(scripts/install_test_tools.sh installs them; scripts/test.sh runs it first)."""

import re
import subprocess

import pytest
from ros_processes import ROOT

FIRMWARE = ROOT / "firmware"
FLASH_BYTES = 253952  # the Mega's flash minus the 8 KiB bootloader (boards.txt)
RAM_BYTES = 8192


@pytest.fixture(scope="module")
def build(tmp_path_factory):
    out = tmp_path_factory.mktemp("firmware")
    result = subprocess.run(["make", "-C", str(FIRMWARE), f"BUILD={out}", "-j2"],
                            capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-4000:]
    return out, result.stdout


def test_firmware_compiles_for_atmega2560_and_fits(build):
    out, report = build
    assert (out / "pamplate_firmware.hex").stat().st_size > 0
    program = int(re.search(r"Program:\s+(\d+) bytes", report).group(1))
    data = int(re.search(r"Data:\s+(\d+) bytes", report).group(1))
    assert 4000 < program < FLASH_BYTES
    assert data < RAM_BYTES / 2  # room left for the stack and the serial buffers


def test_watchdog_is_disabled_before_the_c_runtime_starts(build):
    # After a watchdog reset the watchdog keeps running; it must be off before
    # .data/.bss initialisation (__do_copy_data), i.e. in .init3, or the board resets
    # again before setup() (docs/driver.md).
    symbols = subprocess.run(["avr-nm", "-n", str(build[0] / "pamplate_firmware.elf")],
                             check=True, capture_output=True, text=True).stdout
    address = {line.split()[-1]: int(line.split()[0], 16) for line in symbols.splitlines() if len(line.split()) == 3}
    early = next(v for k, v in address.items() if "early_watchdog_off" in k)
    assert address["__ctors_end"] <= early < address["__do_copy_data"]
