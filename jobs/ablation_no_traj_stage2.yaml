# Ablation "MAPPER w/o traj", stage 2 ("Training Details"): the stage-2 map and crowd with goals limited to
# 15 cells, as the paper did for this variant ("can hardly converge if we sample goals from the whole map, so
# we limit the goal sample range to 15 grids"). Continue from the ablation's own stage-1 run:
#   mapper-pbt train jobs/ablation_no_traj_stage2.yaml --init-from results/<ablation_no_traj stage-1 run>

env:
  observation:
    trajectory: false       # the ablation, as jobs/ablation_no_traj.yaml (the stage-1 weights expect it)

curriculum:
  - name: stage2
    world:
      map: "32_32"          # paper stage 2
      num_agents: 20        # paper stage 2
      num_dynamic: 30       # paper stage 2
      goal_range: 15        # paper: the ablations' stage 2 samples goals within 15 cells

population:
  interaction: shared     # the paper's population: every world holds agents of every member, each learning
                          # from its own; it learns (docs/experiments/recipe.md), so the paper presets use it

a2c:
  value_coef: 0.001       # the authors' code's value-loss weight. From a stage-1 policy, the default 0.5 let the
                          # value head's new stage-2 errors reshape the shared layers: entropy fell from 0.93 to
                          # 0.04 in 27 updates and success from 0.47 to 0.01 (docs/experiments/stage2.md)
