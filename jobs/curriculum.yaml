# The full paper setting: stage 1, then stage 2 ("Training Details"), with the paper's training parameters
# (the defaults: population 4, K = 50, eta = 2, lr = 3e-4, gamma = 0.99, lambda = 0.3).
# The curriculum is written out, although it equals the default, so that this preset does not move if the
# defaults' move-on rule does (the stages' worlds are the paper's, mapper_pbt.config.PAPER_STAGES);
# jobs/cluster.yaml is this file with a larger population (tests/system/test_jobs.py checks it).
#   mapper-pbt train jobs/curriculum.yaml

curriculum:
  - stage: stage1             # paper stage 1: 20x20 map, 4 agents, 10 dynamic obstacles, goals within 7 cells
    generations: 200          # move on after 200 generations (200 x K = 10,000 episodes per member) ...
    success_threshold: 0.95   # ... or earlier, once the best member succeeds in 95% of its episodes
  - stage: stage2             # paper stage 2: 32x32 map, 20 agents, 30 dynamic obstacles, goals anywhere
    generations: 400          # the last stage: twice stage 1's budget, the harder task learns slower

population:
  interaction: shared     # the paper's population: every world holds agents of every member, each learning
                          # from its own; it learns (docs/experiments/recipe/README.md), so the paper presets use it
