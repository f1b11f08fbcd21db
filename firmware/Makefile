# Build the firmware for the Arduino Mega 2560 with Debian's toolchain, no IDE:
#   sudo apt-get install gcc-avr avr-libc arduino-core-avr   (scripts/install_test_tools.sh)
#   make -C firmware            -> build/pamplate_firmware.hex (+ .elf, size report)
#   make -C firmware upload PORT=/dev/ttyACM0   (needs avrdude)
# The Arduino IDE / arduino-cli build the same sketch folder (board "Arduino Mega or
# Mega 2560"). tests/test_firmware_compile.py runs this Makefile.
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
BUILD ?= build
SKETCH := pamplate_firmware
MCU := atmega2560
F_CPU := 16000000L
PORT ?= /dev/ttyACM0

CORE := $(ARDUINO_DIR)/cores/arduino
VARIANT := $(ARDUINO_DIR)/variants/mega
WIRE := $(ARDUINO_DIR)/libraries/Wire/src
FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10819 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR \
	-Os -g -Wall -Wextra -ffunction-sections -fdata-sections -MMD \
	-I$(CORE) -I$(VARIANT) -I$(WIRE) -I$(WIRE)/utility -I$(SKETCH)
CFLAGS := $(FLAGS) -std=gnu11 -flto -fno-fat-lto-objects
CXXFLAGS := $(FLAGS) -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics -flto
# The sketch and our protocol code must build without warnings; the Arduino core is not ours.
OWN_WARNINGS := -Werror

CORE_SOURCES := $(wildcard $(CORE)/*.c $(CORE)/*.cpp $(CORE)/*.S) $(WIRE)/Wire.cpp $(WIRE)/utility/twi.c
CORE_OBJECTS := $(patsubst $(ARDUINO_DIR)/%,$(BUILD)/arduino/%.o,$(CORE_SOURCES))
OWN_OBJECTS := $(BUILD)/$(SKETCH).ino.o $(BUILD)/pamplate_protocol.c.o

all: $(BUILD)/$(SKETCH).hex
	avr-size -C --mcu=$(MCU) $(BUILD)/$(SKETCH).elf

$(BUILD)/arduino/%.c.o: $(ARDUINO_DIR)/%.c
	@mkdir -p $(dir $@)
	avr-gcc $(CFLAGS) -w -c $< -o $@
# Debian's avr-gcc 5.4 defines DECIMAL_DIG (float.h) for C99 only, not for C++11 as the
# core's WString.cpp expects: give it the value float.h would.
$(BUILD)/arduino/%.cpp.o: $(ARDUINO_DIR)/%.cpp
	@mkdir -p $(dir $@)
	avr-g++ $(CXXFLAGS) -DDECIMAL_DIG=__DECIMAL_DIG__ -w -c $< -o $@
$(BUILD)/arduino/%.S.o: $(ARDUINO_DIR)/%.S
	@mkdir -p $(dir $@)
	avr-gcc $(FLAGS) -x assembler-with-cpp -c $< -o $@

# An .ino is C++ with Arduino.h included first (the IDE adds that line).
$(BUILD)/$(SKETCH).ino.o: $(SKETCH)/$(SKETCH).ino $(SKETCH)/pamplate_protocol.h
	@mkdir -p $(BUILD)
	avr-g++ $(CXXFLAGS) $(OWN_WARNINGS) -include Arduino.h -x c++ -c $< -o $@
$(BUILD)/pamplate_protocol.c.o: $(SKETCH)/pamplate_protocol.c $(SKETCH)/pamplate_protocol.h
	@mkdir -p $(BUILD)
	avr-gcc $(CFLAGS) $(OWN_WARNINGS) -c $< -o $@

$(BUILD)/$(SKETCH).elf: $(OWN_OBJECTS) $(CORE_OBJECTS)
	avr-gcc -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections $^ -o $@ -lm

$(BUILD)/$(SKETCH).hex: $(BUILD)/$(SKETCH).elf
	avr-objcopy -O ihex -R .eeprom $< $@

upload: $(BUILD)/$(SKETCH).hex
	avrdude -p $(MCU) -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/*.d $(BUILD)/arduino/*/*/*.d)
.PHONY: all upload clean
