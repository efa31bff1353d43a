# flash: the flasher (host/rotorlink/flash) and the ROM bootloader model
# (sim/bootloader*). Its tests are Python (tests/flash, run by test-py).

.PHONY: bench-flash
BENCHES += bench-flash

# Flashing throughput against the 115200 8E1 line rate (baud/11), through
# the paced bootloader model on a pty.
bench-flash: bootstrap
	@$(PY) tests/bench/bench_flash.py --baud 115200 --size 32768
