"""vdinv: 3D-printable surfaces whose appearance changes with the viewing direction.

Pipeline stages, one module each: ``steps`` (1D step compositing), ``strips`` (the seed's 2D strip
model), ``design2d`` (2D design as an optimisation problem), ``optimize`` (gradient descent with
the ablation techniques), ``ablation`` and ``ablation_report`` (the seed's ablation reproduced),
``cli`` (the ``vdinv`` command).
"""

__version__ = "0.1.0"
