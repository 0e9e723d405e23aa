"""Search helpers: the references a SAR planner would accept (:mod:`~sb3_erppo.search.policies`: lawnmower
sweep, oracle) and task-level evaluation of any policy on the simulator (:mod:`~sb3_erppo.search.evaluation`)."""
