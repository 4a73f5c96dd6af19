"""The scheme's mathematics: pure functions on arrays, no I/O, no clocks."""
