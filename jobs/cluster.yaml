# jobs/curriculum.yaml (the full paper setting) on a Ray cluster: the only differences are the population
# size and the rollout workers per member (tests/test_jobs.py checks that nothing else differs).
# Needs 64 x (1 + 2) = 192 CPUs; see infra/README.md.
#   ray job submit ... -- mapper-pbt train jobs/cluster.yaml --run-id <id>

curriculum:
  - name: stage1
    world:
      map: "20_20"            # paper stage 1: 20x20 map
      num_agents: 4           # paper stage 1
      num_dynamic: 10         # paper stage 1
      goal_range: 7           # paper stage 1: goals sampled within 7 cells
    generations: 200          # move on after 200 generations ...
    success_threshold: 0.95   # ... or once the best member succeeds in 95% of its episodes
  - name: stage2
    world:
      map: "32_32"            # paper stage 2: 32x32 map
      num_agents: 20          # paper stage 2
      num_dynamic: 30         # paper stage 2
      goal_range: null        # paper stage 2: goals anywhere
    generations: 400          # the last stage: twice stage 1's budget

population:
  # interaction: the default, 'self' (the paper presets set 'shared'): 64 members cannot share worlds of 4
  # (stage 1) or 20 (stage 2) agents
  size: 64                    # the cluster population: 16x the laptop's 4, more diversity for selection
  num_rollout_workers: 2      # 2 rollout actors per member step 8 worlds while the member learns
