"""Quality measures: image metrics (PSNR, SSIM, LPIPS) and held-out-view evaluation of a run."""
