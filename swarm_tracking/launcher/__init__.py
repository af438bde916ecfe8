"""swarm_launch: plan, start, watch and stop a swarm run (docs/architecture.md §5)."""
