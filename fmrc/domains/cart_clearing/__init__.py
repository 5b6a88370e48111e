"""Factory cart clearing (section 8 of the 2016 rules): an arm sorts the objects of carts into bins.

Module map (the same roles carry the same names in every domain; see docs/architecture.md):

- formats and generation: ``instance`` (instances, instance files, trials configurations),
  ``generator`` (seeded carts, polyominoes, arrival times)
- world: ``world`` (pybullet, the only module importing it: the arm, mount, tool, cart, bins)
- wire: ``protocol`` (the typed key table), ``messages``
- runner: ``runner`` (pure core: carts, perception, grasps, bin signals, limits), ``node`` (on
  ``fmrc.runner_shell``)
- other nodes: ``partner`` + ``partner_node``, ``monitor`` + ``monitor_node`` (clearance, fcl)
- views: ``plot`` (the instance's cart grid, footprints, priorities, bins)
- command line: ``app``; the domain's contract: ``domain``
"""
