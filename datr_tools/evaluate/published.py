"""The DATR paper's published results on R2S-Val (30 synthetic trees), Tables I-III.

Copied from Qiu et al., *DATR* (``shared/reference/datr_paper.tex``): these are the paper's
numbers, measured by its authors with their metrics and AppleQSM, printed beside ours in the
report and always marked as published. They are not recomputed here.
"""

from __future__ import annotations

PAPER = "Qiu et al., DATR (paper Tables I-III, R2S-Val, 30 trees)"

# Table I: geometric reconstruction quality; CD-l2 in metres, JSD.
TABLE_I = {
    "Nerfacto": {"cd_l2_m": 0.0514, "cd_l2_std_m": 0.0185, "jsd": 0.6643, "jsd_std": 0.0220},
    "InstantMesh": {"cd_l2_m": 0.0355, "cd_l2_std_m": 0.0136, "jsd": 0.6644, "jsd_std": 0.0258},
    "InstantMesh-FT": {"cd_l2_m": 0.0252, "cd_l2_std_m": 0.0088, "jsd": 0.6559, "jsd_std": 0.0328},
    "DATR (MM-Recon)": {"cd_l2_m": 0.0246, "cd_l2_std_m": 0.0095, "jsd": 0.6559, "jsd_std": 0.0300},
}

# Table II: trunk diameter; MAE in cm, MAPE in %; mean, std, 75th percentile.
# "R2S-Val" is the ground-truth point cloud through AppleQSM (our "gt" row).
TABLE_II = {
    "R2S-Val (GT cloud)": {
        "mae": 0.09,
        "mae_std": 0.04,
        "mae_p75": 0.12,
        "mape_pct": 1.64,
        "mape_std_pct": 0.61,
        "mape_p75_pct": 2.05,
    },
    "Nerfacto": {
        "mae": 3.10,
        "mae_std": 5.57,
        "mae_p75": 6.85,
        "mape_pct": 61.71,
        "mape_std_pct": 123.23,
        "mape_p75_pct": 144.76,
    },
    "InstantMesh": {
        "mae": 2.24,
        "mae_std": 1.53,
        "mae_p75": 3.27,
        "mape_pct": 40.93,
        "mape_std_pct": 27.61,
        "mape_p75_pct": 59.54,
    },
    "InstantMesh-FT": {
        "mae": 0.82,
        "mae_std": 0.33,
        "mae_p75": 1.04,
        "mape_pct": 14.97,
        "mape_std_pct": 5.80,
        "mape_p75_pct": 18.88,
    },
    "DATR (MM-Recon)": {
        "mae": 0.47,
        "mae_std": 0.26,
        "mae_p75": 0.64,
        "mape_pct": 8.67,
        "mape_std_pct": 4.79,
        "mape_p75_pct": 11.90,
    },
}

# Table III: primary branch count; MAE in branches, MAPE in %; mean, std, 75th percentile.
TABLE_III = {
    "R2S-Val (GT cloud)": {
        "mae": 1.47,
        "mae_std": 1.86,
        "mae_p75": 2.72,
        "mape_pct": 6.06,
        "mape_std_pct": 7.07,
        "mape_p75_pct": 10.82,
    },
    "Nerfacto": {
        "mae": 8.13,
        "mae_std": 4.76,
        "mae_p75": 11.34,
        "mape_pct": 34.25,
        "mape_std_pct": 18.43,
        "mape_p75_pct": 46.67,
    },
    "InstantMesh": {
        "mae": 8.53,
        "mae_std": 3.46,
        "mae_p75": 10.87,
        "mape_pct": 35.78,
        "mape_std_pct": 13.76,
        "mape_p75_pct": 45.05,
    },
    "InstantMesh-FT": {
        "mae": 5.70,
        "mae_std": 2.51,
        "mae_p75": 7.39,
        "mape_pct": 23.85,
        "mape_std_pct": 9.58,
        "mape_p75_pct": 30.31,
    },
    "DATR (MM-Recon)": {
        "mae": 4.13,
        "mae_std": 2.23,
        "mae_p75": 5.64,
        "mape_pct": 17.18,
        "mape_std_pct": 8.66,
        "mape_p75_pct": 23.02,
    },
}
