"""The benchmark (``rlmpc bench``) and the peers it measures ours against."""
