# Baseline PRIMAL* ("Experiment Settings"): MAPPER's observation and network, trained as PRIMAL is: one shared
# network updated asynchronously by A3C workers, goal-conditioned (no global-planner guidance).
# Otherwise the stage-1 setting.
#   mapper-pbt train jobs/primal_star.yaml

extends: stage1.yaml        # the paper's stage 1, 30 minutes as jobs/stage1.yaml (so the two compare at equal
                            # wall time)

env:
  guidance:
    enabled: false          # goal-conditioned, as PRIMAL: the vector points to the goal, no off-route term

a2c:
  lr: 5.0e-5                # paper: PRIMAL* does not converge at 3e-4; "we set the learning rate ... 0.00005"

population:
  size: 1                   # A3C trains one shared network: there is no population to select from
  num_rollout_workers: 4    # 4 asynchronous workers, each stepping its own worlds (PRIMAL's A3C style)
  interaction: self         # one network drives every agent: no members to share a world (the default,
                            # against jobs/stage1.yaml's shared population)

run:
  algorithm: a3c            # the baseline's training procedure
