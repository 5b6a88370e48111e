"""Traffic network of Dubins cars (section 7 of the 2016 rules).

Module map (the same roles carry the same names in every domain; see docs/architecture.md):

- formats: ``instance`` (problem instances, trials configurations), ``roads`` (RND road networks)
- generation: ``generator`` (random networks, each trial's instance and duration, seeded)
- world: ``lanes`` (lane geometry, labels, spawn poses), ``dynamics`` (unicycles, input bounds),
  ``collision`` (car bodies, python-fcl), ``paths`` (driving along lanes)
- wire: ``protocol`` (the typed key table), ``messages``
- runner: ``runner`` (pure core), ``node`` (on ``fmrc.runner_shell``; node name
  ``dubins_traffic_maestro``)
- other nodes, each a pure core and its node: ``monitor`` + ``monitor_node`` (labels and
  infractions), ``tracker`` + ``tracker_node`` (pose tracker emulator), ``eagents`` +
  ``eagents_node`` (adversaries)
- records: ``record`` (the trajectory's columns and their reader)
- judging: ``monitor`` (recomputed offline from the record), ``score`` (six criteria, 2016 rule),
  ``summary`` (the trial table)
- views: ``plot`` (PNG), ``replay`` (rerun)
- command line: ``app``; the domain's contract: ``domain``
"""
