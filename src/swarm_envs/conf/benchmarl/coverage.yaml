# BenchMARL task "swarm_envs/coverage": keywords of swarm_envs.torchrl.make_env on top
# of the coverage task's defaults (2-D case-1 field, 3000 agents, 600 steps).
# The setting that learns the diffusion law D = c / sqrt(F) (see docs/clients.md).
# Coverage-v2's defaults (make_env's default too); version: 0 gives the old ones.
version: 2
controls: [diffusion]
observations: [field]
# Per-agent difference reward r_i = -(c_j / P_j - 1): credit for each agent's cell.
reward: difference
# Start uniform: from the Gaussian at the centre (where F peaks) the transient rewards
# high D at high F, the opposite of the invariant law.
init: uniform
# Reward cells finer than the 8x8 metric grid (the difference reward cannot tell
# apart the agents of one cell).
metric_grid: 16
# Actions in [-1, 1] mapped onto [0, d_max].
normalize_actions: true
# The policy sees (log F - centre) / half-range of the field's log range, in [-1, 1].
log_features: true
