"""The Mitsuba plugin vdinv adds: the ``face_color`` texture, which reads a mesh's per-triangle
colour attribute ``face_color`` (linear RGB) times a constant ``scale``, for BSDFs that refuse
Mitsuba's own ``mesh_attribute`` texture.

``roughplastic`` (the surface tier's glossy resin, :func:`vdinv.materials.surface_bsdf`) asks its
diffuse texture for its mean when it loads, to choose how often it samples its specular lobe, and
``mesh_attribute`` has no mean (Mitsuba 3.9.1: ``Texture::mean(): not implemented``). This texture
evaluates the attribute the same way and reports :data:`SAMPLING_MEAN`: the mean only sets the
lobes' sampling rates, so it changes the noise, never the expectation. Gradients reach the
attribute through ``eval_attribute_3`` (the mesh's ``face_color`` parameter), as with
``mesh_attribute``.
"""

from __future__ import annotations

FACE_COLOR_TEXTURE = "face_color"  # the plugin's name in load_dict dictionaries
SAMPLING_MEAN = 0.5  # the mean reported to roughplastic: a mid albedo
_registered: set[str] = set()  # the variants the texture is registered for


def register(mi) -> None:
    """Register the ``face_color`` texture for Mitsuba's current variant (once per variant)."""
    variant = mi.variant()
    if variant in _registered:
        return

    class FaceColor(mi.Texture):
        """The mesh attribute ``face_color`` of the intersected shape (linear RGB) times the
        property ``scale`` (default 1)."""

        def __init__(self, props):
            mi.Texture.__init__(self, props)
            self.scale = props.get("scale", 1.0)

        def eval(self, si, active=True):
            return si.shape.eval_attribute_3("face_color", si, active) * self.scale

        def eval_1(self, si, active=True):
            return mi.luminance(self.eval(si, active))

        def mean(self):
            return SAMPLING_MEAN

        def to_string(self):
            return f"FaceColor[attribute = face_color, scale = {self.scale}]"

    mi.register_texture(FACE_COLOR_TEXTURE, lambda props: FaceColor(props))
    _registered.add(variant)
