# `mapper-general`: the paper's policy carried onto layouts it has never seen (issue 12). One stage on maps
# drawn per episode: warehouse shelf rows, uniform random maps and rooms joined by doors of 20-40 cells a
# side, and the paper's 32x32 map, with about the paper's stage-2 crowd. Trained from a policy that has
# learnt the paper's two stages, so that stage 1 (20_20, 4 agents) is not repeated here:
#   mapper-pbt train jobs/general.yaml --init-from mapper --run-id general       # fine-tune the shipped mapper
#   mapper-pbt train jobs/general_stage1.yaml --run-id g1 && \
#       mapper-pbt train jobs/general.yaml --init-from results/g1                # from scratch, drawn layouts
#   mapper-pbt policy export results/general --name mapper-general
# The shipped policies/mapper-general is one generation of this stage with --set env.guidance.mode=carrot
# --set model.mask_blocked_moves=true --set a2c.critic_warmup_updates=100000 --set run.max_generations=1: its
# policy is mapper's (fine-tuning lowered training success; docs/experiments/general/README.md).
#   mapper-pbt eval --suite jobs/eval/generated.yaml --method mapper --method mapper-general --method lra_star
# One stage, not stage 1 + this one in a file: a2c settings hold for a whole run, and from trained weights
# the value weight must be the code's 0.001 (docs/experiments/stage2/README.md), stage 1 from scratch needs 0.5.
# Every map seed is drawn per episode with bit 45 set and never bit 46, so no layout here is one of
# jobs/eval/generated.yaml's (tests/world/test_map_source.py). Layouts: mapper-pbt maps generate KIND --list-params.

extends: stage2.yaml        # the paper's population, as stage 2, and the authors' code's value-loss weight 0.001,
                            # as every preset that starts from trained weights: the default 0.5 collapsed stage 2
                            # from stage 1 (docs/experiments/stage2/README.md); the curriculum below replaces stage 2's

curriculum:
  - name: general           # the only stage
    world:
      map_draw: per_episode  # every episode plays a new map; its identity is in the episode's `map` column
      map_pool:              # one entry drawn uniformly per episode (the world is 40 x 40: smaller maps are
                             # padded with obstacles, the observation is that of the map alone)
        - "32_32"            # the paper's stage-2 map, a quarter of the episodes: keep what stage 2 learnt
        - "generate:warehouse?height=20..40&width=20..40&shelf_length=4..10&aisle=1..2&cross_aisle=1..3&margin=1..3&pallets=0..0.02"
        - "generate:random?height=20..40&width=20..40&density=0.1..0.3"
        - "generate:rooms?height=20..40&width=20..40&room=4..7&door=1..2"
      num_agents: 20        # the paper's stage-2 crowd
      num_dynamic: 15       # fewer than stage 2's 30: a 20 x 20 rooms map has about 200 free cells
      goal_range: null      # goals anywhere, as stage 2
