# Ablation "MAPPER w/o traj" ("Experiment Settings", the success-rate comparison table): the stage-1 setting without the trajectory channel
# (channel 1 of the observation is a constant 1, so past positions of others are invisible).
#   mapper-pbt train jobs/ablation_no_traj.yaml

extends: stage1.yaml        # the paper's stage 1, 30 minutes as jobs/stage1.yaml (so the two compare at equal
                            # wall time), the paper's population (interaction: shared)

env:
  observation:
    trajectory: false       # the ablation
