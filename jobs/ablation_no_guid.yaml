# Ablation "MAPPER w/o guid" ("Experiment Settings", the success-rate comparison table): the stage-1 setting without the global planner's
# guidance (the vector points to the final goal, channel 2 is constant, no off-route penalty).
#   mapper-pbt train jobs/ablation_no_guid.yaml

env:
  guidance:
    enabled: false          # the ablation

curriculum:                 # as jobs/stage1.yaml
  - name: stage1
    world:
      map: "20_20"          # paper stage 1
      num_agents: 4         # paper stage 1
      num_dynamic: 10       # paper stage 1
      goal_range: 7         # paper stage 1

run:
  max_wall_time_s: 1800     # 30 minutes, as jobs/stage1.yaml, so the two compare at equal wall time

population:
  interaction: shared     # the paper's population: every world holds agents of every member, each learning
                          # from its own; it learns (docs/experiments/recipe.md), so the paper presets use it
