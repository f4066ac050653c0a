"""Multi-layer top-view grid maps (paper Section V)."""
