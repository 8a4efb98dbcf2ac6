"""Bare-metal replay of the controller on each embedded target under QEMU: program, its data, runner."""
