# The simavr harness (docs/firmware.md): a host program that runs the firmware's ELF.
#   sudo apt-get install simavr libsimavr-dev libsimavrparts1 libelf-dev   (scripts/install_test_tools.sh)
#   make -C firmware/simavr BUILD=/tmp/x      -> /tmp/x/pamplate_board
BUILD ?= build
SOURCES := board.c touchscreen.c mpu6050.c
CFLAGS := -O2 -g -std=gnu11 -Wall -Wextra -Werror $(shell pkg-config --cflags simavr)
LDLIBS := $(shell pkg-config --libs simavr) -lelf -lm

$(BUILD)/pamplate_board: $(SOURCES) board.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(SOURCES) -o $@ $(LDLIBS)

clean:
	rm -f $(BUILD)/pamplate_board
.PHONY: clean
