"""On-demand benchmarks (``make bench``); each reports ratios against a baseline in the same run."""
