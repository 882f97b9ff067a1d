"""Application jobs and the ``pam`` command line, on top of every other layer.

:mod:`.reproduce` (the paper's experiments), :mod:`.calibrate` (Table 4 calibration),
:mod:`.synth` (synthetic plant data), :mod:`.identify` / :mod:`.diagnose` (file-based
identification and diagnosis jobs), :mod:`.mpc_jobs` (``pam schedule`` / ``pam mpc``),
:mod:`.trials` (withheld-effect plant files) and :mod:`.cli` (console script ``pam``).
Nothing below imports this package.
"""
