# The full paper setting: stage 1, then stage 2 ("Training Details"), with the paper's training parameters
# (the defaults: population 4, K = 50, eta = 2, lr = 3e-4, gamma = 0.99, lambda = 0.3).
# The curriculum is written out, although it equals the default, so that this preset does not move if the
# defaults do; jobs/cluster.yaml is this file with a larger population (tests/test_jobs.py checks it).
# Map names are quoted: YAML reads an unquoted 20_20 as the integer 2020.
#   mapper-pbt train jobs/curriculum.yaml

curriculum:
  - name: stage1
    world:
      map: "20_20"            # paper stage 1: 20x20 map
      num_agents: 4           # paper stage 1
      num_dynamic: 10         # paper stage 1
      goal_range: 7           # paper stage 1: goals sampled within 7 cells
    generations: 200          # move on after 200 generations (200 x K = 10,000 episodes per member) ...
    success_threshold: 0.95   # ... or earlier, once the best member succeeds in 95% of its episodes
  - name: stage2
    world:
      map: "32_32"            # paper stage 2: 32x32 map
      num_agents: 20          # paper stage 2
      num_dynamic: 30         # paper stage 2
      goal_range: null        # paper stage 2: goals anywhere
    generations: 400          # the last stage: twice stage 1's budget, the harder task learns slower

population:
  interaction: shared     # the paper's population: every world holds agents of every member, each learning
                          # from its own; it learns (docs/experiments/recipe.md), so the paper presets use it
