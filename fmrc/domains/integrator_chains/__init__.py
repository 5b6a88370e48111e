"""Scaling chains of integrators (section 6 of the 2016 rules).

Module map (the same roles carry the same names in every domain; see docs/architecture.md):

- formats: ``instance`` (problem instances, trials configurations), ``polytope``, ``spec``
  (forms (7) and (8)), ``lasso`` (section 9.2 declarations)
- generation: ``generator`` (the reference's distributions), ``hardcases`` (known realizability)
- wire: ``protocol`` (the typed key table), ``messages``
- runner: ``runner`` (pure core), ``node`` (on ``fmrc.runner_shell``), ``dynamics`` (exact ZOH),
  ``labeler``
- controller side: ``client`` (the SDK for Python controllers)
- judging: ``checker`` (exact in continuous time), ``oracle`` (realizability ground truth),
  ``score`` (2016 rule and weighted criteria), ``summary`` (the trial table)
- views: ``plot`` (PNG), ``replay`` (rerun), ``stat`` (`fmrc stat`)
- command line: ``app``; the domain's contract: ``domain``
"""
