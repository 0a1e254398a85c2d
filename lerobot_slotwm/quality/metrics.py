"""Scores for slots and imagined frames: FG-ARI and mBO (segmentation), PSNR and SSIM (images).

Segmentation scores take integer label maps of any shape: one frame (H, W), or a whole video (T, H, W), in which case
a slot must keep following its object through time to score well (this is how SAVi reports FG-ARI on videos).
`foreground` is a boolean map of the same shape that says which pixels belong to an object that counts. In
Language-Table these are the blocks, the pole and the arm: they are the things that move and that the world model must
predict. The board and the floor are background: they fill most of the image, so a score that counted them would be
high for a model that only found the board.

Image scores take float images in [0, 1] shaped (..., C, H, W) and give one value per image (...).
"""

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

SSIM_WINDOW_SIZE = 11
SSIM_SIGMA = 1.5
# Wang et al. 2004: the stabilising constants are (0.01 L)^2 and (0.03 L)^2 for images of range L.
SSIM_K1, SSIM_K2 = 0.01, 0.03


def _check_label_maps(true_labels, pred_labels, foreground) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    true_labels, pred_labels, foreground = np.asarray(true_labels), np.asarray(pred_labels), np.asarray(foreground)
    if not (true_labels.shape == pred_labels.shape == foreground.shape):
        raise ValueError(
            f"true_labels, pred_labels and foreground must have one shape, got {true_labels.shape}, "
            f"{pred_labels.shape} and {foreground.shape}"
        )
    if foreground.dtype != np.bool_:
        raise TypeError(f"foreground must be a boolean map, got dtype {foreground.dtype}")
    return true_labels, pred_labels, foreground


def _pairs(counts: np.ndarray) -> np.ndarray:
    """Number of unordered pixel pairs in groups of `counts` pixels."""
    return counts * (counts - 1) / 2


def _contingency(first: np.ndarray, second: np.ndarray) -> np.ndarray:
    """(distinct values of first, distinct values of second) table of pixel counts."""
    _, first_index = np.unique(first, return_inverse=True)
    _, second_index = np.unique(second, return_inverse=True)
    rows, columns = first_index.max() + 1, second_index.max() + 1
    counts = np.bincount(first_index.ravel() * columns + second_index.ravel(), minlength=rows * columns)
    return counts.reshape(rows, columns).astype(np.float64)


def fg_ari(true_labels, pred_labels, foreground) -> float:
    """Adjusted Rand index between two labellings of the foreground pixels only.

    1 when the predicted groups are exactly the true objects (whatever the label values), about 0 for a labelling no
    better than chance (e.g. every pixel in one slot), negative when worse. NaN when no pixel is foreground.
    """
    true_labels, pred_labels, foreground = _check_label_maps(true_labels, pred_labels, foreground)
    true_fg, pred_fg = true_labels[foreground], pred_labels[foreground]
    if true_fg.size == 0:
        return float("nan")
    contingency = _contingency(true_fg, pred_fg)
    index = _pairs(contingency).sum()
    true_pairs = _pairs(contingency.sum(axis=1)).sum()
    pred_pairs = _pairs(contingency.sum(axis=0)).sum()
    expected = true_pairs * pred_pairs / _pairs(np.float64(true_fg.size))
    maximum = (true_pairs + pred_pairs) / 2
    if maximum == expected:
        # Only when both labellings are one group, or both all single pixels: they are then the same partition.
        return 1.0
    return float((index - expected) / (maximum - expected))


def mean_best_overlap(true_labels, pred_labels, foreground) -> float:
    """mBO: for every true foreground object, the best IoU with any predicted group; the mean over the objects.

    A true object is a label value found on foreground pixels; its region is those pixels. Predicted groups are
    taken over the whole image (a slot that also covers background pays for it in its IoU). NaN without foreground.
    """
    true_labels, pred_labels, foreground = _check_label_maps(true_labels, pred_labels, foreground)
    if not foreground.any():
        return float("nan")
    pred_values, pred_index = np.unique(pred_labels, return_inverse=True)
    pred_index = pred_index.reshape(pred_labels.shape)
    num_groups = len(pred_values)
    predicted_area = np.bincount(pred_index.ravel(), minlength=num_groups).astype(np.float64)
    object_values, object_index = np.unique(true_labels[foreground], return_inverse=True)
    num_objects = len(object_values)
    intersection = np.bincount(
        object_index.ravel() * num_groups + pred_index[foreground], minlength=num_objects * num_groups
    ).reshape(num_objects, num_groups)
    object_area = intersection.sum(axis=1, keepdims=True)
    iou = intersection / (object_area + predicted_area[None] - intersection)
    return float(iou.max(axis=1).mean())


def _check_images(prediction: Tensor, target: Tensor) -> None:
    if prediction.shape != target.shape or prediction.ndim < 3:
        raise ValueError(
            f"prediction and target must be images of one shape (..., C, H, W), got {tuple(prediction.shape)} "
            f"and {tuple(target.shape)}"
        )


def psnr(prediction: Tensor, target: Tensor, max_value: float = 1.0) -> Tensor:
    """Peak signal-to-noise ratio in dB per image (...); inf for identical images."""
    _check_images(prediction, target)
    mse = (prediction.double() - target.double()).pow(2).mean(dim=(-3, -2, -1))
    return (10 * torch.log10(max_value**2 / mse)).float()


def gaussian_window(size: int = SSIM_WINDOW_SIZE, sigma: float = SSIM_SIGMA) -> Tensor:
    """(size,) normalised 1-D gaussian; SSIM's 2-D window is its outer product with itself."""
    offsets = torch.arange(size, dtype=torch.float64) - (size - 1) / 2
    weights = torch.exp(-(offsets**2) / (2 * sigma**2))
    return weights / weights.sum()


def ssim(
    prediction: Tensor,
    target: Tensor,
    max_value: float = 1.0,
    window_size: int = SSIM_WINDOW_SIZE,
    sigma: float = SSIM_SIGMA,
) -> Tensor:
    """Structural similarity per image (...), Wang et al. 2004: local statistics under a gaussian window, computed
    per channel where the window fits entirely inside the image ("valid"), averaged over channels and positions."""
    _check_images(prediction, target)
    *leading, channels, height, width = prediction.shape
    if min(height, width) < window_size:
        raise ValueError(f"SSIM needs images of at least {window_size}x{window_size} pixels, got {height}x{width}")
    window = gaussian_window(window_size, sigma).to(prediction.device)

    def local_mean(images: Tensor) -> Tensor:
        images = F.conv2d(images, window.view(1, 1, -1, 1))
        return F.conv2d(images, window.view(1, 1, 1, -1))

    x = prediction.double().reshape(-1, 1, height, width)
    y = target.double().reshape(-1, 1, height, width)
    mean_x, mean_y = local_mean(x), local_mean(y)
    variance_x = local_mean(x * x) - mean_x**2
    variance_y = local_mean(y * y) - mean_y**2
    covariance = local_mean(x * y) - mean_x * mean_y
    c1, c2 = (SSIM_K1 * max_value) ** 2, (SSIM_K2 * max_value) ** 2
    similarity = ((2 * mean_x * mean_y + c1) * (2 * covariance + c2)) / (
        (mean_x**2 + mean_y**2 + c1) * (variance_x + variance_y + c2)
    )
    return similarity.reshape(*leading, channels, -1).mean(dim=(-2, -1)).float()
