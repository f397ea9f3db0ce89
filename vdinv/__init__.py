"""vdinv: 3D-printable surfaces whose appearance changes with the viewing direction.

One module per stage or concept; the README's Layout section lists every module. The pipeline's
stages, each a ``*_stage`` module with the command of the same name, are ``design_stage`` (the
analytic design), ``predict_stage``, ``check_stage`` (the Mitsuba check), ``finetune_stage``,
``bounds_stage`` and ``run_stage`` (every stage in order, then ``report``). Under them: the models
(``steps``, ``strips``, ``cameras``, ``heightfield``: the analytic renderer; ``mitsuba_scene``,
``mitsuba_render``, ``materials``: the physically based one), the optimisation (``losses``,
``design2d``, ``design3d``, ``optimize``, ``finetune``), the inputs (``scenes``, ``targets``,
``designs``, ``printers``, ``config``), the print (``printability``, ``mesh``, ``exports``,
``gamut``), colour (``colorimetry``, ``colour_params``), files (``io``, ``imaging``,
``checkpoints``), the figures and tables (``plots``, ``documents``, ``compare``, ``report``), the
studies (``ablation``, ``sweep`` and their reports, ``bounds``, ``perspective_bounds``) and ``cli`` (the ``vdinv`` command).
"""

__version__ = "0.1.0"

from vdinv.mitsuba_env import point_drjit_at_libllvm  # noqa: E402

point_drjit_at_libllvm()  # Dr.Jit reads the path at its import, which a user's script may do after ours
