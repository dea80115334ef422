# Baseline PRIMAL*, stage 2 ("Training Details"): the stage-2 map and goals anywhere, but, as the paper says,
# "the proper learning rate depends on agents number because of its centralized training nature, so we keep
# the agents size and learning rate as in the first stage": 4 agents, lr 5e-5. Continue from its stage 1:
#   mapper-pbt train jobs/primal_star_stage2.yaml --init-from results/<primal_star stage-1 run>

env:
  guidance:
    enabled: false          # goal-conditioned, as jobs/primal_star.yaml

a2c:
  lr: 5.0e-5                # paper: PRIMAL*'s stage-1 learning rate, kept
  value_coef: 0.001         # as jobs/stage2.yaml: from stage-1 weights, 0.5 collapsed MAPPER's stage 2
                            # (docs/experiments/stage2.md)

population:
  size: 1                   # A3C: one shared network, as jobs/primal_star.yaml
  num_rollout_workers: 4    # 4 asynchronous workers, as jobs/primal_star.yaml

run:
  algorithm: a3c            # the baseline's training procedure

curriculum:
  - name: stage2
    world:
      map: "32_32"          # paper stage 2
      num_agents: 4         # paper: PRIMAL* keeps the stage-1 agent count
      num_dynamic: 30       # paper stage 2
      goal_range: null      # paper stage 2: goals anywhere
