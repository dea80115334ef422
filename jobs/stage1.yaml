# The paper's first curriculum stage ("Training Details"), alone, for 30 minutes:
# 4 agents and 10 dynamic obstacles on the 20x20 map, starts within 7 cells of their goals.
#   mapper-pbt train jobs/stage1.yaml
# The training parameters are the defaults, which are the paper's numbers (pinned by tests/system/test_jobs.py):
# population 4, K = 50 episodes per generation, eta = 2, lr = 3e-4, gamma = 0.99, lambda = 0.3.

curriculum:
  - stage: stage1         # the only stage, the paper's (mapper_pbt.config.PAPER_STAGES: "4 agents and 10
                          # dynamic obstacles in a 20 x 20 map with 7 grid goal-sample range"); the run stays
                          # on it until the wall-time limit

run:
  max_wall_time_s: 1800   # 30 minutes: long enough to see the success rate climb on a laptop

population:
  interaction: shared     # the paper's population: every world holds agents of every member, each learning
                          # from its own; it learns (docs/experiments/recipe/README.md), so the paper presets use it
