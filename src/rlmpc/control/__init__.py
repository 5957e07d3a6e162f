"""The controllers: Laguerre bases (Eq. 11), the LQR, the condensed QP and DAQP (Eq. 12),
LMPC and robust tube LMPC (Eqs. 13-18), the tube over a speed envelope, and the
slip-adaptive wrapper."""
