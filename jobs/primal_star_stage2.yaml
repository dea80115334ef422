# Baseline PRIMAL*, stage 2 ("Training Details"): the stage-2 map and goals anywhere, but, as the paper says,
# "the proper learning rate depends on agents number because of its centralized training nature, so we keep
# the agents size and learning rate as in the first stage": 4 agents, lr 5e-5. Continue from its stage 1:
#   mapper-pbt train jobs/primal_star_stage2.yaml --init-from results/<primal_star stage-1 run>

extends: primal_star.yaml   # the baseline: goal-conditioned, PRIMAL*'s stage-1 learning rate 5e-5 kept (paper),
                            # A3C with one shared network and 4 asynchronous workers

a2c:
  value_coef: 0.001         # as jobs/stage2.yaml: from stage-1 weights, 0.5 collapsed MAPPER's stage 2
                            # (docs/experiments/stage2/README.md)

run:
  max_wall_time_s: null     # no wall-time limit (the default): stage 1's 30 minutes were for comparing at equal
                            # wall time

curriculum:
  - stage: stage2           # paper stage 2: 32x32 map, 30 dynamic obstacles, goals anywhere
    world:
      num_agents: 4         # paper: PRIMAL* keeps the stage-1 agent count
