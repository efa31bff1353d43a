# The closed loop's timing (issue 9): loop rate and jitter in real time, the
# lockstep speed, and the age of the sensor data each control step used.
.PHONY: bench-fly
BENCHES += bench-fly
bench-fly: bootstrap sim-lib
	@$(PY) -m tests.bench.bench_fly
