"""Evaluation: image metrics (the four of Table 1), visual-hull IoU, results tables."""

from .image import METRIC_KEYS, MetricSuite, evaluate_images, lpips_distance, mask_iou, psnr, ssim
from .paired import paired_comparisons, paired_difference, paired_markdown, write_per_view_csv
from .report import write_results_table, write_summary_json
from .visual_hull import VisualHull, carve_visual_hull, hull_iou, hull_mesh, render_hull_masks

__all__ = ["METRIC_KEYS", "MetricSuite", "evaluate_images", "lpips_distance", "mask_iou", "psnr", "ssim",
           "paired_comparisons", "paired_difference", "paired_markdown", "write_per_view_csv",
           "write_results_table", "write_summary_json", "VisualHull", "carve_visual_hull", "hull_iou", "hull_mesh",
           "render_hull_masks"]
