"""`LeanAdam`: PyTorch's fused Adam with the per-step bookkeeping taken off the hot path (bitwise the same numbers).

An optimiser, not an algorithm: `algorithms.base.adam` builds it for every network; `optimizer_step` is how the
agents step any optimiser.
"""

from __future__ import annotations

import torch
import torch.optim.optimizer as torch_optimizer  # not an attribute of torch.optim in every release


class LeanAdam(torch.optim.Adam):
    """`torch.optim.Adam(fused=True)` whose step calls the fused kernel directly.

    `Optimizer.step`'s generic bookkeeping (grouping tensors by device and dtype, state checks) costs about as
    much as the fused kernel on a 256-256 network, and every update takes one or two steps. The lean step issues
    the same two calls as `torch.optim.adam._fused_adam` (`_foreach_add_` on the step counts, then
    `torch._fused_adam_`), so the numbers are bitwise those of `Adam(fused=True)` (a test checks it); it falls
    back to `Adam.step` for the first step (state initialisation), a closure, mixed devices or dtypes, or a torch
    without the kernel. State dicts are `Adam`'s.

    `step()` keeps torch's wrapper (step hooks, the profiler's "Optimizer.step" label), which costs another
    ~38 us a call here. The agents call `lean_step()`, which skips that wrapper when it has nothing to do: no
    step hook registered (global or on this optimiser) and no profiler running.
    """

    _kernel = getattr(torch, "_fused_adam_", None)

    def step(self, closure=None):
        if closure is None and self._fused_step():
            return None
        return super().step(closure)

    def lean_step(self) -> None:
        """`step()`, minus torch's hook and profiler wrapper whenever no hook or profiler could observe it."""
        if self._observed() or not self._fused_step():
            self.step()

    def _observed(self) -> bool:
        hooks = [getattr(torch_optimizer, name, None) for name in ("_global_optimizer_pre_hooks", "_global_optimizer_post_hooks")]
        hooks += [getattr(self, name, None) for name in ("_optimizer_step_pre_hooks", "_optimizer_step_post_hooks")]
        profiler_on = getattr(torch.autograd, "_profiler_enabled", lambda: True)
        step_wrapped = "step" in self.__dict__  # e.g. an LR scheduler's call counter on this instance
        return step_wrapped or any(h is None or len(h) for h in hooks) or profiler_on()

    def _fused_step(self) -> bool:
        """The step through the fused kernel; False (nothing done) where only `Adam.step` can take it."""
        groups = self._fusable_groups()
        if groups is None:
            return False
        for group, params, states in groups:
            if params:
                self._fused_group_step(group, params, states)
        return True

    def _fusable_groups(self) -> list[tuple[dict, list, list]] | None:
        """[(group, params with a gradient, their states)] of every param group; None where the fused kernel cannot take
        the step: no kernel, a first step (no state yet), an option the lean step leaves to `Adam.step`, or more than one
        (device, dtype)."""
        if self._kernel is None:
            return None
        groups = []
        for group in self.param_groups:
            params = [p for p in group["params"] if p.grad is not None]
            states = [self.state.get(p) for p in params]
            if not all(states) or _needs_generic_step(group):
                return None
            groups.append((group, params, states))
        if len({(p.device, p.dtype) for _, ps, _ in groups for p in ps}) > 1:
            return None
        return groups

    def _fused_group_step(self, group: dict, params: list, states: list) -> None:
        """One param group's step: its step counts + 1, then the fused Adam kernel (`torch.optim.adam._fused_adam`'s two calls)."""
        steps = [st["step"] for st in states]
        torch._foreach_add_(steps, 1)
        beta1, beta2 = group["betas"]
        self._kernel(params, [p.grad for p in params], [st["exp_avg"] for st in states], [st["exp_avg_sq"] for st in states],
                     [], steps, amsgrad=False, lr=group["lr"], beta1=beta1, beta2=beta2, weight_decay=group["weight_decay"],
                     eps=group["eps"], maximize=False, grad_scale=None, found_inf=None)


def _needs_generic_step(group: dict) -> bool:
    """An Adam option the fused kernel call here does not pass (amsgrad, maximize, differentiable, decoupled weight decay)."""
    return any(group.get(k) for k in ("amsgrad", "maximize", "differentiable", "decoupled_weight_decay"))

def optimizer_step(optimizer: torch.optim.Optimizer) -> None:
    """`optimizer.step()`, through `LeanAdam.lean_step` where it can."""
    (optimizer.lean_step if isinstance(optimizer, LeanAdam) else optimizer.step)()
