"""Paper-claims benchmark runner (Tables II-IV, Fig. 9/11 analogs) on gym_bimanual; run with `python -m benchmarks.reproduce`."""
