# Pendubot I/O firmware (ATmega2560 / Arduino Mega 2560, 16 MHz) and its host tests.
#
#   make host-test   gcc: build test/test_protocol.c + src/protocol.c, run on test/vectors.txt;
#                    build test/test_device.c + src/device.c (the logic, hardware faked), run it
#   make host-test-san  the same with AddressSanitizer and UBSan
#   make avr         avr-gcc -mmcu=atmega2560 -Os -> build/pendubot.elf/.hex, print avr-size
#   make cycles      worst-case cycle count of the sample ISR from avr-objdump (tools/isr_cycles.py)
#   make flash       avrdude over the Arduino bootloader (PORT=/dev/ttyACM0)
#   make emu         the emulated board (emu/board_emu.c over libsimavr) and the image it runs
#
# Debian/Ubuntu packages: gcc make (host-test); gcc-avr avr-libc binutils-avr (avr, cycles);
# avrdude (flash only); simavr libsimavr-dev libsimavrparts1 pkg-config (emu).

BUILD   ?= build
CC      ?= gcc
PYTHON  ?= python3
HOST_CFLAGS ?= -std=c99 -O2 -g -Wall -Wextra -Werror -pedantic

MCU     := atmega2560
F_CPU   := 16000000UL
AVR_CC  := avr-gcc
AVR_OBJCOPY := avr-objcopy
AVR_OBJDUMP := avr-objdump
AVR_SIZE := avr-size
AVR_CFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -std=gnu99 -Wall -Wextra -Werror \
              -ffunction-sections -fdata-sections -fno-strict-aliasing -g
AVR_LDFLAGS := -mmcu=$(MCU) -Wl,--gc-sections
PORT    ?= /dev/ttyACM0

AVR_SRC := src/main.c src/device.c src/protocol.c src/hctl2032.c src/mcp4725.c src/uart.c
AVR_HDR := $(wildcard src/*.h)

EMU_CFLAGS ?= -std=gnu99 -O2 -g -Wall -Wextra -Werror
EMU_PKG := $(shell pkg-config --cflags --libs simavr 2>/dev/null || echo -I/usr/include/simavr -lsimavr)

.PHONY: all host-test host-test-san avr cycles flash emu clean
all: host-test avr

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/test_protocol: test/test_protocol.c src/protocol.c src/protocol.h | $(BUILD)
	$(CC) $(HOST_CFLAGS) -Isrc -o $@ test/test_protocol.c src/protocol.c

$(BUILD)/test_device: test/test_device.c src/device.c src/protocol.c $(wildcard src/*.h) | $(BUILD)
	$(CC) $(HOST_CFLAGS) -Isrc -o $@ test/test_device.c src/device.c src/protocol.c

host-test: $(BUILD)/test_protocol $(BUILD)/test_device
	$(BUILD)/test_protocol test/vectors.txt
	$(BUILD)/test_device

host-test-san:
	$(MAKE) host-test BUILD=$(BUILD)/san \
	  HOST_CFLAGS="$(HOST_CFLAGS) -fsanitize=address,undefined -fno-sanitize-recover=all"

$(BUILD)/pendubot.elf: $(AVR_SRC) $(AVR_HDR) | $(BUILD)
	$(AVR_CC) $(AVR_CFLAGS) $(AVR_LDFLAGS) -o $@ $(AVR_SRC)

$(BUILD)/pendubot.hex: $(BUILD)/pendubot.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

$(BUILD)/pendubot.lst: $(BUILD)/pendubot.elf
	$(AVR_OBJDUMP) -d $< > $@

avr: $(BUILD)/pendubot.hex $(BUILD)/pendubot.lst
	@$(AVR_SIZE) -A $(BUILD)/pendubot.elf | awk '$$1==".text"||$$1==".data"||$$1==".bss"{s[$$1]=$$2} \
	  END{printf "avr-size: flash %d B (.text+.data) of 262144 (%.2f%%), RAM %d B (.data+.bss) of 8192 (%.2f%%)\n", \
	  s[".text"]+s[".data"], 100*(s[".text"]+s[".data"])/262144, s[".data"]+s[".bss"], 100*(s[".data"]+s[".bss"])/8192}'
	@$(AVR_SIZE) $(BUILD)/pendubot.elf

cycles: $(BUILD)/pendubot.lst
	$(PYTHON) tools/isr_cycles.py $(BUILD)/pendubot.lst __vector_17 --period-us 800

flash: $(BUILD)/pendubot.hex
	avrdude -p m2560 -c wiring -P $(PORT) -b 115200 -D -U flash:w:$<:i

$(BUILD)/pendubot_emu: emu/board_emu.c | $(BUILD)
	$(CC) $(EMU_CFLAGS) -o $@ emu/board_emu.c $(EMU_PKG) -lutil

emu: $(BUILD)/pendubot_emu $(BUILD)/pendubot.elf

# only what this Makefile builds: BUILD may be any folder (tests and CI pass an absolute one)
clean:
	rm -f $(addprefix $(BUILD)/,pendubot.elf pendubot.hex pendubot.lst test_protocol test_device pendubot_emu)
	rm -rf $(BUILD)/san
	-rmdir $(BUILD) 2>/dev/null || true
