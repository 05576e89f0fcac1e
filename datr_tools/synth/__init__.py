"""The Real2Sim data engine: synthetic tall-spindle apple trees with exact ground truth, an
orchard scene around them and a ZED X Mini capture simulator (``datr synth``)."""
