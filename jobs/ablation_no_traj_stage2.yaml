# Ablation "MAPPER w/o traj", stage 2 ("Training Details"): the stage-2 map and crowd with goals limited to
# 15 cells, as the paper did for this variant ("can hardly converge if we sample goals from the whole map, so
# we limit the goal sample range to 15 grids"). Continue from the ablation's own stage-1 run:
#   mapper-pbt train jobs/ablation_no_traj_stage2.yaml --init-from results/<ablation_no_traj stage-1 run>

extends: stage2.yaml        # the paper's stage 2, its population (interaction: shared) and the authors' code's
                            # value-loss weight 0.001: from a stage-1 policy, the default 0.5 collapsed stage 2
                            # (docs/experiments/stage2/README.md)

env:
  observation:
    trajectory: false       # the ablation, as jobs/ablation_no_traj.yaml (the stage-1 weights expect it)

curriculum:
  - stage: stage2           # paper stage 2: 32x32 map, 20 agents, 30 dynamic obstacles
    world:
      goal_range: 15        # paper: the ablations' stage 2 samples goals within 15 cells
