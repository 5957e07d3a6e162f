"""``rlmpc bench --embedded``: our exported step against the embedded MPC code generators
(TinyMPC, CVXPYgen), from Python, in C loops on the host and on the emulated Cortex-M4F.

The peers live in virtual environments of their own (:mod:`.environments`); the job
scripts run there (``tinympc_job.py``, ``cvxpygen_job.py``) import nothing of rlmpc.
"""
