"""Export of controllers to embedded targets, and the tools to check them there.

:mod:`rlmpc.export.board` builds C programs for an emulated Cortex-M4F (QEMU's
``mps2-an386``) and runs them, so that exported code can be checked against the Python
implementation on the instruction set and floating-point unit it is meant for.
"""
