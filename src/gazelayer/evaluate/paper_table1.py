"""The paper's Table 1 (Sec. 5.3), transcribed: MSE (0-255) and SSIM of the four displays on the
three scenes, at three focus distances and three uncertainties. :mod:`gazelayer.evaluate.quality`
reports ours beside it."""

from __future__ import annotations

__all__ = ["FOCI", "PAPER_TABLE1"]

#: the three true focus distances of every scene, in Table 1's order.
FOCI = ("front", "center", "back")

_P = {  # Table 1 transcribed: sigma -> scene -> display -> (MSE front/center/back, SSIM front/center/back)
    0.3: {
        "hall": {
            "ours": ((17.50, 6.56, 264.67), (0.989, 0.997, 0.985)),
            "varifocal": ((23.83, 14.59, 288.69), (0.989, 0.995, 0.942)),
            "static_lf": ((64.27, 25.99, 506.33), (0.949, 0.964, 0.897)),
            "conventional": ((323.66, 113.03, 489.36), (0.870, 0.947, 0.903)),
        },
        "shelf": {
            "ours": ((11.40, 49.91, 116.58), (0.988, 0.981, 0.992)),
            "varifocal": ((11.49, 62.39, 269.00), (0.988, 0.978, 0.985)),
            "static_lf": ((89.42, 359.53, 396.32), (0.921, 0.886, 0.888)),
            "conventional": ((78.57, 94.36, 193.30), (0.928, 0.964, 0.985)),
        },
        "candle": {
            "ours": ((20.25, 118.18, 32.32), (0.981, 0.964, 0.980)),
            "varifocal": ((22.80, 140.84, 171.52), (0.978, 0.957, 0.882)),
            "static_lf": ((127.81, 982.28, 362.75), (0.891, 0.759, 0.792)),
            "conventional": ((177.01, 235.49, 262.94), (0.867, 0.932, 0.816)),
        },
    },
    0.6: {
        "hall": {
            "ours": ((23.94, 12.35, 267.04), (0.986, 0.994, 0.962)),
            "varifocal": ((37.25, 17.55, 500.89), (0.981, 0.992, 0.897)),
            "static_lf": ((76.47, 35.63, 581.41), (0.942, 0.960, 0.882)),
            "conventional": ((325.47, 115.17, 597.42), (0.871, 0.947, 0.879)),
        },
        "shelf": {
            "ours": ((11.65, 48.57, 56.72), (0.988, 0.980, 0.985)),
            "varifocal": ((19.35, 92.48, 114.82), (0.980, 0.965, 0.980)),
            "static_lf": ((90.49, 426.37, 478.87), (0.920, 0.868, 0.910)),
            "conventional": ((80.26, 112.38, 112.10), (0.927, 0.957, 0.983)),
        },
        "candle": {
            "ours": ((20.94, 113.78, 91.60), (0.979, 0.963, 0.938)),
            "varifocal": ((33.43, 220.79, 271.49), (0.968, 0.934, 0.805)),
            "static_lf": ((132.23, 1193.05, 349.55), (0.888, 0.722, 0.792)),
            "conventional": ((177.63, 279.53, 316.82), (0.867, 0.919, 0.773)),
        },
    },
    0.9: {
        "hall": {
            "ours": ((32.03, 16.14, 383.53), (0.982, 0.992, 0.962)),
            "varifocal": ((51.34, 25.66, 687.87), (0.974, 0.988, 0.897)),
            "static_lf": ((85.64, 43.71, 657.11), (0.937, 0.957, 0.897)),
            # printed "/14.58": an OCR slip for 714.58
            "conventional": ((327.50, 118.21, 714.58), (0.871, 0.946, 0.879)),
        },
        "shelf": {
            "ours": ((14.10, 55.08, 87.23), (0.985, 0.977, 0.977)),
            "varifocal": ((26.04, 121.69, 179.03), (0.974, 0.953, 0.963)),
            "static_lf": ((92.84, 458.69, 402.08), (0.919, 0.856, 0.918)),
            "conventional": ((82.43, 130.62, 143.91), (0.927, 0.949, 0.975)),
        },
        "candle": {
            "ours": ((24.87, 130.29, 158.27), (0.975, 0.957, 0.891)),
            "varifocal": ((40.81, 292.49, 349.69), (0.961, 0.912, 0.747)),
            "static_lf": ((130.73, 1291.82, 381.59), (0.889, 0.702, 0.780)),
            "conventional": ((178.39, 323.95, 366.50), (0.867, 0.904, 0.734)),
        },
    },
}

#: The paper's Table 1: ``PAPER_TABLE1[(sigma, scene, focus, display)] = {"mse": ..., "ssim": ...}``.
PAPER_TABLE1 = {
    (s, sc, FOCI[i], d): {"mse": v[0][i], "ssim": v[1][i]}
    for s, scenes in _P.items()
    for sc, ds in scenes.items()
    for d, v in ds.items()
    for i in range(3)
}
