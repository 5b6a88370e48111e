# a point of R^k; an EMPTY point has a meaning of its own (end of trial on state, "unrealizable" as first input)
float64[] point
