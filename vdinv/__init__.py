"""vdinv: 3D-printable surfaces whose appearance changes with the viewing direction.

One module per stage or concept: ``steps`` (1D step compositing), ``strips`` (the seed's 2D strip
model), ``cameras`` (views and rays), ``heightfield`` (the 3D analytic renderer), ``losses``,
``design2d`` and ``design3d`` (design as optimisation problems), ``optimize`` (gradient descent with
the ablation techniques), ``targets``, ``scenes``, ``designs`` (design files), ``colorimetry``
(CIELAB, CIEDE2000), ``imaging`` (EXR, PNG), ``design_stage`` and ``predict_stage`` (the pipeline's
stages), ``ablation`` and ``ablation_report`` (the seed's ablation reproduced), ``cli`` (the
``vdinv`` command).
"""

__version__ = "0.1.0"

from vdinv.mitsuba_env import point_drjit_at_libllvm  # noqa: E402

point_drjit_at_libllvm()  # Dr.Jit reads the path at its import, which a user's script may do after ours
