"""Sets, offline: zonotopes, the minimal RPI approximation (Rakovic et al. 2005) and the
tube's invariance checks, tightenings and membership test (paper Eqs. 13-18)."""
