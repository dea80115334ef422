# jobs/curriculum.yaml (the full paper setting) on a Ray cluster: the only difference is the population
# size (tests/system/test_jobs.py checks that nothing else differs).
# Needs 64 CPUs (one per member, its worlds in its own process); see infra/README.md.
#   ray job submit ... -- mapper-pbt train jobs/cluster.yaml --run-id <id>

extends: curriculum.yaml      # both stages, their move-on rule, and the paper's population (interaction: shared):
                              # with 64 members and worlds of 4 (stage 1) or 20 (stage 2) agents the worlds draw
                              # their members (each host's worlds hold the 4 or 20 members of its window on a
                              # seeded ring, one slot each, dealt per episode: population/slots.py), so weight
                              # traffic grows linearly

population:
  size: 64                    # the cluster population: 16x the laptop's 4, more diversity for selection
                              # members_per_actor stays 1 (curriculum.yaml's): each member has a core here, and
                              # a host of k members runs them one after another in one interpreter while it
                              # reserves k cores (not measured on a cluster); k = 4 saves memory, 185-195 MB a
                              # member against 647-660 MB (docs/experiments/population_scale/README.md):
                              # --set population.members_per_actor=4 where memory, not cores, is short
