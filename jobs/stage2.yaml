# The paper's second curriculum stage alone: 20 agents and 30 dynamic obstacles on the 32x32 map, goals
# anywhere ("Training Details"). From scratch, or from a stage-1 run: --init-from results/<stage-1 run>
# (jobs/README.md); jobs/curriculum.yaml runs both stages in one run, as the
# paper does. Training parameters are the defaults (the paper's numbers).
#   mapper-pbt train jobs/stage2.yaml

curriculum:
  - stage: stage2         # the only stage, the paper's (PAPER_STAGES: "a more complex 32 x 32 map without
                          # goal-sample limitation")

population:
  interaction: shared     # the paper's population: every world holds agents of every member, each learning
                          # from its own; it learns (docs/experiments/recipe/README.md), so the paper presets use it

a2c:
  value_coef: 0.001       # the authors' code's value-loss weight. From a stage-1 policy, the default 0.5 let the
                          # value head's new stage-2 errors reshape the shared layers: entropy fell from 0.94 to
                          # 0.04 in 27 updates and success from 0.47 to 0.01 (docs/experiments/stage2/README.md)
