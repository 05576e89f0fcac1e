"""DATR Tools: single-view 3D reconstruction and phenotyping of dormant apple trees.

Stages (one subpackage each): ``synth`` (Real2Sim data engine), ``io``, ``mask``,
``recon``, ``scale``, ``skeleton``, ``traits``, ``export``, ``evaluate``, ``viz`` and ``cli``.
Units are SI (metres) unless a name says otherwise (``_cm``, ``_mm``, ``_deg``).
"""

__version__ = "0.1.0"
