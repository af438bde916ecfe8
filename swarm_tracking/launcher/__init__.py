"""swarm_launch: plan, start, watch and stop a swarm run (DESIGN.md §5)."""
