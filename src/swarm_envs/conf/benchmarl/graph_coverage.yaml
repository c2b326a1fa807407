# BenchMARL task "swarm_envs/graph_coverage": keywords of swarm_envs.torchrl.make_env
# (task="graph_coverage") on top of the graph coverage task's defaults.
reward: difference
normalize_actions: true
log_features: false
