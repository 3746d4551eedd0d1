"""Firmware simulation: the exported C kernel in a fixed-rate control loop on the host and on
emulated Cortex-M4F/M7 (QEMU), with parity, instruction counts, memory and latency budgets."""
