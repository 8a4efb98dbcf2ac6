"""CasADi to C: generated files in ``generated/``, the hand-written controller layer in
``codegen/c``, its build into ``build/lib``, and the ctypes binding that Python uses."""
