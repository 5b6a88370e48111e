"""Traffic network of Dubins cars (section 7 of the 2016 rules).

Module map (the same roles carry the same names in every domain; see docs/architecture.md):

- formats and generation: ``roads`` (RND road networks), ``generator`` (instances, trials
  configurations and random networks)
- world: ``lanes`` (lane geometry and labels), ``dynamics`` (unicycles, spawning),
  ``collision`` (car bodies, python-fcl), ``paths`` (driving along lanes)
- wire: ``protocol`` (the typed key table), ``messages``
- runner: ``maestro`` (pure core), ``node`` (on ``fmrc.runner_shell``)
- other nodes: ``monitor`` (labels and infractions), ``tracker`` (pose tracker emulator),
  ``eagents`` (adversaries)
- judging: ``monitor`` (recomputed offline from the record), ``score`` (six criteria, 2016 rule),
  ``summary`` (the trial table)
- views: ``plot`` (PNG), ``replay`` (rerun)
- command line: ``app``; the domain's contract: ``domain``
"""
