# A doors curriculum meant to be learnable from where the shipped mapper-code is (issue 24): the second try after
# jobs/code_passages.yaml, whose doors stage lost success (docs/experiments/code_recipe/README.md). What differs
# from that curriculum, each change aimed at what its rows showed (jams at one-cell doors between small rooms):
#   - doors two cells wide come first, and one-cell doors enter at a small share (1 entry of 5) of the first pool;
#   - fewer agents (12, not 16-20) and bigger rooms (5-8 cells, not 3-6), so fewer agents queue at one door;
#   - the paper's stage-2 map stays in every pool (a fifth of the episodes), so what stage 2 learnt is rehearsed;
#   - a fine-tuning learning rate a third of the default (1e-4, not 3e-4).
#   mapper-pbt train jobs/code_doors.yaml --init-from mapper-code --run-id doors
# Map seeds are drawn per episode with bit 45 set and never bit 46 (seeds.py): no layout here is one an evaluation
# suite plays (jobs/eval/validation.yaml's families included); no Table I map is in a pool.

extends: code_stage1.yaml       # the code's world, guidance (carrot), reward table, learner and evolution interval
                                # (100 episodes); its shared population of 4 members, 3 slots each of a
                                # 12-agent world (a cheaper stand-in for one network per agent)

model:
  mask_blocked_moves: true      # as mapper-code was trained (the masked variant of the code's recipe)

a2c:
  lr: 1.0e-4                    # fine-tuning: a third of the paper's 3e-4, which both earlier stages used

evolution:
  fitness: success_return       # ranks by success (return as tie-break): waiting before a door cannot spread

curriculum:
  - name: wide-doors            # doors and corridors two cells wide, one-cell doors at a fifth of the episodes
    generations: 30             # at most 30 generations here
    success_threshold: 0.9      # or on once the best member brings 90 % of its agents home
    world:
      map_draw: per_episode     # a new layout every episode
      map_pool:
        - "32_32"
        - "generate:rooms?height=20..40&width=20..40&room=5..8&door=2"
        - "generate:warehouse?height=20..40&width=20..40&aisle=2&cross_aisle=1..2"
        - "generate:maze?height=21..41&width=21..41&corridor=2&loops=0.3..0.5"
        - "generate:rooms?height=20..40&width=20..40&room=5..8&door=1"
      num_agents: 12            # fewer than stage 2's 20: a door passes one agent a step
      num_dynamic: 8            # about one obstacle per 40 free cells on a 20x20 rooms map
      goal_range: null          # goals anywhere
  - name: one-cell-doors        # one-cell doors and aisles in most episodes, the stage-2 map kept
    world:
      map_draw: per_episode     # a new layout every episode
      map_pool:
        - "32_32"
        - "generate:rooms?height=20..40&width=20..40&room=5..8&door=1"
        - "generate:rooms?height=20..40&width=20..40&room=3..6&door=1"
        - "generate:warehouse?height=20..40&width=20..40&aisle=1&cross_aisle=1..2"
        - "generate:maze?height=21..41&width=21..41&corridor=2&loops=0.3..0.5"
      num_agents: 12            # as the first stage
      num_dynamic: 6            # fewer: a blind obstacle in a one-cell door blocks it both ways
      goal_range: null          # goals anywhere
