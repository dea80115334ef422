# Ablation "MAPPER w/o guid" ("Experiment Settings", the success-rate comparison table): the stage-1 setting without the global planner's
# guidance (the vector points to the final goal, channel 2 is constant, no off-route penalty).
#   mapper-pbt train jobs/ablation_no_guid.yaml

extends: stage1.yaml        # the paper's stage 1, 30 minutes as jobs/stage1.yaml (so the two compare at equal
                            # wall time), the paper's population (interaction: shared)

env:
  guidance:
    enabled: false          # the ablation
