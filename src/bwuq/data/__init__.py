"""Records and what is read from them: the manifest and CSV records, their conditioning into
periodic harmonic tests, signals and time grids, the experiment, units and force offsets."""
