"""Novel-view evaluation of reconstruction methods on the held-out dense-view evaluation set."""

from .runner import EvalConfig, evaluate_methods, write_evaluation

__all__ = ["EvalConfig", "evaluate_methods", "write_evaluation"]
