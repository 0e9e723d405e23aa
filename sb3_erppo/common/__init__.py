"""Machinery shared by the algorithm, the DSA learner and the workflow: files that are never half-written
(:mod:`~sb3_erppo.common.files`), checkpoints and their manifest (:mod:`~sb3_erppo.common.checkpoints`), the
ambiguity maths (:mod:`~sb3_erppo.common.ambiguity`) and schedules (:mod:`~sb3_erppo.common.schedules`).

Nothing here imports :mod:`sb3_erppo.dsa`, :mod:`sb3_erppo.zoo` or :mod:`maritime_env`.
"""
