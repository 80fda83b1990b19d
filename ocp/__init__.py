"""ocp: direct-collocation optimal control of the climbing gait, on climbot's model.

`ocp.step.GaitProblem` builds one NLP for a step or the whole cycle;
`ocp.search.search` enumerates passive schedules on it; `ocp.run.optimise`
is the `climbot optimise` command as a library call.
"""
