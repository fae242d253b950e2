"""pendubot_sim: the simulator node (sim_node) — the plant model integrated in real time,
publishing what the driver publishes (docs/sim.md)."""
