# PPO hyperparameters keyed by setting (rl-baselines3-zoo style).
# `env` holds AgentVecEnv keywords on top of the coverage defaults; every other key is
# a PPO argument except n_swarms / total_timesteps / normalize_obs /
# log_std_schedule ([start, end] of the exploration log std, annealed linearly) /
# lr_schedule ("linear": decay to 0) / features ("log": the network sees log F and
# ∇F/F, the same transform ships inside the numpy policy) / action_bias_init (start
# named controls at a normalised value, e.g. switching: -1 is H = 0) / fields
# (train over seeded random fields: n_fields at once, train_seeds [lo, hi),
# validation_seeds for checkpoint selection; seeds ≥ 10000 are held out) / eval_env
# (env keywords of the evaluations that differ from training's) / features "log_rel"
# (log(F / f_min) with f_min the field's minimum, as the laws are given it, and ∇F/F)
# / output ("log": the network's u ∈ [−1, 1] is the fraction exp(k(u − 1)) of the
# bounds, k = output_scale) / residual ({law, bound, window}: the network corrects an
# analytic law, see all_controls_residual_ppo) / select ("late": lowest late
# distance, the default; "speed": soonest to 1.2× the floor among checkpoints ending
# within 1.1× of it).
# Timesteps count agent-steps (one SB3 "env step" per agent slot).

# Can PPO rediscover D ∝ 1/sqrt(F) from the field value alone?
diffusion_field:
  env:
    controls: [diffusion]
    observations: [field]
    reward: difference
    # Start uniform: from the default Gaussian at the centre (where F peaks) the
    # transient rewards high D at high F, the opposite of the invariant law.
    init: uniform
    # A finer reward grid than the 8x8 metric: the difference reward cannot tell
    # apart agents of one cell, and case 1's mid-range F lives in a thin annulus.
    metric_grid: 16
  n_swarms: 2
  total_timesteps: 12_000_000
  normalize_obs: true
  features: log
  log_std_schedule: [-1.0, -3.0]
  n_steps: 32
  batch_size: 12000
  n_epochs: 4
  learning_rate: 1.0e-3
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [32, 32]
    log_std_init: -1.0

# Diffusion plus active→passive switching, field observation.
diffusion_switching:
  env:
    controls: [diffusion, switching]
    observations: [field]
    reward: difference
    # Start uniform: from the default Gaussian at the centre (where F peaks) the
    # transient rewards high D at high F, the opposite of the invariant law.
    init: uniform
    # A finer reward grid than the 8x8 metric: the difference reward cannot tell
    # apart agents of one cell, and case 1's mid-range F lives in a thin annulus.
    metric_grid: 16
  n_swarms: 2
  total_timesteps: 12_000_000
  normalize_obs: true
  action_bias_init: {switching: -1.0}
  features: log
  log_std_schedule: [-1.0, -3.0]
  n_steps: 32
  batch_size: 12000
  n_epochs: 4
  learning_rate: 1.0e-3
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [32, 32]
    log_std_init: -1.0

# All controls with field, gradient and time: can it beat the laws on time-to-floor?
all_controls:
  env:
    controls: [diffusion, drift, switching]
    observations: [field, gradient, time]
    reward: difference
    # Start uniform: from the default Gaussian at the centre (where F peaks) the
    # transient rewards high D at high F, the opposite of the invariant law.
    init: uniform
    # A finer reward grid than the 8x8 metric: the difference reward cannot tell
    # apart agents of one cell, and case 1's mid-range F lives in a thin annulus.
    metric_grid: 16
  n_swarms: 2
  total_timesteps: 12_000_000
  normalize_obs: true
  action_bias_init: {switching: -1.0}
  features: log
  log_std_schedule: [-1.5, -3.0]
  n_steps: 64
  batch_size: 24000
  n_epochs: 4
  learning_rate: 2.0e-4
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5

# The diffusion-only policy trained on many fields: can it learn the law itself
# (D = c/√F with c = d_max·√min F) rather than a lookup table of one field? Fields are
# drawn from the seeded random family (random:SEED, √(max F·min F) = 1, contrast 4–40, modes
# 2–4 per axis); 4 at once, new ones every episode. Seeds 10000+ are the
# benchmark's held-out fields and never used here. Short training episodes (300
# steps) and 1000 agents per field buy field diversity within a small budget;
# evaluation (eval_env) runs the benchmark's 600 steps with 3000 agents.
diffusion_random_fields:
  env:
    controls: [diffusion]
    observations: [field]
    reward: difference
    init: uniform
    metric_grid: 16
    n_agents: 1000
    max_steps: 300
  eval_env:
    n_agents: 3000
    max_steps: 600
  fields:
    n_fields: 4
    train_seeds: [0, 5000]
    validation_seeds: [5000, 5001]
  n_swarms: 1
  total_timesteps: 4_000_000
  normalize_obs: true
  features: log
  # Wider exploration than diffusion_field's [-1, -3]: with the shorter budget the
  # narrow noise was what limited each update (validation distance at 2 M
  # agent-steps 0.204 with [-1, -3], 0.082 with [-0.5, -2]; docs/learning.md).
  log_std_schedule: [-0.5, -2.0]
  n_steps: 32
  batch_size: 8000
  n_epochs: 8
  # 1e-3 and 4 epochs (as diffusion_field) moved the policy too little per update
  # within this budget (approx. KL ~0.002; validation distance 0.24 after 3 M
  # agent-steps, the law's 0.053): larger steps.
  learning_rate: 3.0e-3
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [32, 32]
    log_std_init: -0.5

# As diffusion_random_fields, but the network is told the field's minimum, as the
# laws are: its field input is u = log(F / f_min), per training field. The diffusion
# law is then the one function D = d_max·exp(−u/2) on every field (issue 15:
# a policy of F alone cannot know min F, which sets the law's gain).
diffusion_random_fields_rel:
  env:
    controls: [diffusion]
    observations: [field]
    reward: difference
    init: uniform
    metric_grid: 16
    n_agents: 1000
    max_steps: 300
  eval_env:
    n_agents: 3000
    max_steps: 600
  fields:
    n_fields: 4
    train_seeds: [0, 5000]
    validation_seeds: [5000, 5001]
  n_swarms: 1
  total_timesteps: 4_000_000
  normalize_obs: true
  features: log_rel
  # Wider exploration than diffusion_field's [-1, -3]: with the shorter budget the
  # narrow noise was what limited each update (validation distance at 2 M
  # agent-steps 0.204 with [-1, -3], 0.082 with [-0.5, -2]; docs/learning.md).
  log_std_schedule: [-0.5, -2.0]
  n_steps: 32
  batch_size: 8000
  n_epochs: 8
  # 1e-3 and 4 epochs (as diffusion_field) moved the policy too little per update
  # within this budget (approx. KL ~0.002; validation distance 0.24 after 3 M
  # agent-steps, the law's 0.053): larger steps.
  learning_rate: 3.0e-3
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [32, 32]
    log_std_init: -0.5

# The restricted function class: log_rel input, no hidden layer, log output
# (D = d_max·exp(k(u_net − 1)), u_net linear in log(F / f_min)): every policy of the
# class is a power law D ∝ F^s capped at d_max, and the diffusion law is one of them
# (s = −½). output_scale 2 spans D/d_max down to e⁻⁴, below the law's 1/√40.
diffusion_random_fields_powerlaw:
  env:
    controls: [diffusion]
    observations: [field]
    reward: difference
    init: uniform
    # The 8x8 metric's own grid and 1200-step training episodes (t = 2.4, twice the
    # benchmark's): with 300-step episodes, mostly transient from the uniform start,
    # the learned exponent was -0.60 (the law's -0.5); -0.57 with 1200 steps on the
    # 16x16 grid, -0.54 with both (docs/learning.md, runs F-L).
    metric_grid: 8
    n_agents: 1000
    max_steps: 1200
  eval_env:
    n_agents: 3000
    max_steps: 600
  fields:
    n_fields: 4
    train_seeds: [0, 5000]
    validation_seeds: [5000, 5001]
  n_swarms: 1
  total_timesteps: 6_000_000
  normalize_obs: true
  features: log_rel
  output: log
  output_scale: 2.0
  # Start at D = d_max/2 everywhere, as the linear-output settings do (their network
  # outputs ~0): 1 + ln(1/2)/k.
  action_bias_init: {diffusion: 0.653}
  # The noise acts on log D (k·σ): it biases the deterministic gain by a factor
  # exp(−(kσ)²) and not the exponent. kσ from 0.8 to 0.1 (log σ −0.92 → −3); with
  # log σ −0.5 → −2 (kσ = 1.2 at first) the gain ended 4.5× too low.
  log_std_schedule: [-0.92, -3.0]
  n_steps: 32
  batch_size: 8000
  n_epochs: 8
  # Two parameters: a constant, larger step (3e-3 linear moved them too little).
  learning_rate: 1.0e-2
  lr_schedule: constant
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: []
    log_std_init: -0.92

# All three controls as a residual on the advection–diffusion law (residual policy
# learning, Silver et al. 2018): the network's output r ∈ [−2, 2] is added to the
# law's normalised action (then clipped to [−1, 1]); its last layer starts at zero,
# so training starts at the law. The law's c1, c2 come from the training field's
# bounds and ship in the policy's record (residual_of). Field, gradient and time in.
# window: the residual acts only while t/T < 0.2 (the law's own time to 1.2× the
# floor is t/T ≈ 0.17), and training episodes stop there (a curriculum on time):
# all the data is spent on the transient, and the end state is the law's. Trained
# from the task's own Gaussian start, where the time to 1.2× the floor is measured;
# 1000 agents per swarm for more episodes per agent-step; checkpoint selection
# "speed" (soonest to 1.2× the floor among those whose late distance is within
# 1.1× of it). Ablations (docs/learning.md, "All three controls"): the same without
# the window (all_controls_residual_nowindow) and without the residual
# (all_controls_direct). The shipped all_controls_residual policy is trained by
# baselines/train_es.py instead (PPO never made this residual faster than the law).
all_controls_residual_ppo:
  env:
    controls: [diffusion, drift, switching]
    observations: [field, gradient, time]
    reward: difference
    n_agents: 1000
  eval_env:
    n_agents: 3000
  residual:
    law: advection–diffusion law
    bound: 2.0
    window: 0.2
  select: speed
  n_swarms: 1
  total_timesteps: 6_000_000
  normalize_obs: true
  features: log
  log_std_schedule: [-1.5, -3.0]
  n_steps: 120
  batch_size: 12000
  n_epochs: 8
  learning_rate: 5.0e-4
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5

all_controls_residual_nowindow:
  env:
    controls: [diffusion, drift, switching]
    observations: [field, gradient, time]
    reward: difference
    n_agents: 1000
  eval_env:
    n_agents: 3000
  residual:
    law: advection–diffusion law
    bound: 2.0
  select: speed
  n_swarms: 1
  total_timesteps: 6_000_000
  normalize_obs: true
  features: log
  log_std_schedule: [-1.5, -3.0]
  n_steps: 120
  batch_size: 12000
  n_epochs: 8
  learning_rate: 5.0e-4
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5

all_controls_direct:
  env:
    controls: [diffusion, drift, switching]
    observations: [field, gradient, time]
    reward: difference
    n_agents: 1000
  eval_env:
    n_agents: 3000
  action_bias_init: {switching: -1.0}
  select: speed
  n_swarms: 1
  total_timesteps: 6_000_000
  normalize_obs: true
  features: log
  log_std_schedule: [-1.5, -3.0]
  n_steps: 120
  batch_size: 12000
  n_epochs: 8
  learning_rate: 5.0e-4
  lr_schedule: linear
  gamma: 0.95
  gae_lambda: 0.9
  ent_coef: 0.0
  clip_range: 0.2
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.5
