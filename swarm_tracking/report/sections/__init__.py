"""The report's metric sections (docs/architecture.md §7), one a module: lattice, tracking,
safety, estimation, servo, compute (real-time factor, latency, CPU), faults (recovery after each), and what
the recorder left out.
report.compute puts them together."""
