# jobs/curriculum.yaml (the full paper setting) on a Ray cluster: the only difference is the population
# size (tests/test_jobs.py checks that nothing else differs).
# Needs 64 CPUs (one per member, its worlds in its own process); see infra/README.md.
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
  interaction: shared         # the paper's population, as jobs/curriculum.yaml: with 64 members and worlds of 4
                              # (stage 1) or 20 (stage 2) agents the worlds draw their members (each host's
                              # worlds hold the 4 or 20 members of its window on a seeded ring, one slot each,
                              # dealt per episode: population/slots.py), so weight traffic grows linearly
  size: 64                    # the cluster population: 16x the laptop's 4, more diversity for selection
