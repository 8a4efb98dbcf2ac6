"""Bare-metal replay of the controller on a Cortex-M4F under QEMU: recording, program, runner."""
