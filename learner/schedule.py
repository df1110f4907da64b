"""AdamW with a linear learning-rate warm-up, one per network (REFERENCE: 200 steps)."""

from __future__ import annotations

import torch


def warmup_factor(update: int, warmup_steps: int) -> float:
    """Learning-rate multiplier of the update numbered `update` (0-based): grows linearly
    from 1 / warmup_steps to 1 over warmup_steps updates, then stays 1."""
    if warmup_steps <= 0:
        return 1.0
    return min(1.0, (update + 1) / warmup_steps)


def make_optimiser(module: torch.nn.Module, lr: float, weight_decay: float,
                   warmup_steps: int) -> tuple[torch.optim.Optimizer, torch.optim.lr_scheduler.LambdaLR]:
    """AdamW over the module's parameters and its warm-up schedule (step it after each update)."""
    optimiser = torch.optim.AdamW(module.parameters(), lr=lr, weight_decay=weight_decay)
    scheduler = torch.optim.lr_scheduler.LambdaLR(optimiser, lambda u: warmup_factor(u, warmup_steps))
    return optimiser, scheduler
