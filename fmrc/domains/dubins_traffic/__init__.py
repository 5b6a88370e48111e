"""Traffic network of Dubins cars (challenge rules, section 7).

Pure, I/O-free core: road networks (`roads`), lane geometry and labels
(`lanes`), random networks, instances and trials configuration (`generator`),
unicycle dynamics and spawning (`dynamics`), car-body collisions (`collision`).
"""
