"""bodysize build tools: everything that makes or checks the shipped files, never shipped itself.

Population synthesis from MakeHuman (:mod:`.population`, :mod:`.makehuman`),
the asset rebuilders (:mod:`.template`, :mod:`.regions`, :mod:`.landmarks`,
:mod:`.joints`, :mod:`.rig`, :mod:`.measurement_models`), evaluation against
held-out bodies (:mod:`.evaluate`, :mod:`.baselines`, :mod:`.recovery_eval`)
and benchmarks (:mod:`.bench`).  It imports the run-time core ``bodysize_addon``
by absolute imports; the core never imports it except when one of these
commands is run (``python -m bodysize_addon population ...``, see
``bodysize_addon.cli``).  The extension zip excludes this folder.
"""
