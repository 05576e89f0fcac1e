"""Evaluation: geometry and trait metrics, the harness behind ``datr evaluate``, and its report."""
