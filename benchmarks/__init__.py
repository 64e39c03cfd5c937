"""rotorscope's benchmarks: samples per second and real-time factor, ours beside plain numpy/scipy
and pure Python in the same run. Run ``python -m benchmarks`` (not part of the test suite)."""
