"""Pure maths, NumPy only (no GL, no web framework): the core Scene type, cameras, transfer functions,
integration of segments, the clip region, and the float64 reference renderer the GL path is tested against."""
