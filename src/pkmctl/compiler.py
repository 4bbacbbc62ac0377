"""How pkmctl compiles its kernels: Numba's nopython pipeline with copy propagation.

Every compiled part of the closed loop (the loop itself, the plant's derivative, the observers,
the controllers, the supervisor, the runtime's period) is written as small functions that Numba
inlines into their caller (``inline="always"``). Numba inlines at the level of its own IR: each
argument of an inlined function becomes a copy of the caller's variable, and the copy of an array
costs a reference-count increment and decrement (two atomic operations) every time it runs, which
LLVM cannot remove. The loop of a Table 4 run executes thousands of them per sampling period.

:func:`kernel` compiles with Numba's own nopython pipeline plus the two IR simplifications that
Numba applies to every function compiled with ``parallel=True``: variables that SSA split only to
merge them again are merged back (after the phi nodes are stripped), then copies are propagated
(twice, after the rewrites; without Numba's dead-code removal, which can drop a write into a view
it does not recognise as one). Generators are compiled by Numba's pipeline unchanged. Measured:
the Table 4 loop goes from 1.49 µs to 1.06 µs per period, with bit-identical results (the
simplifications remove copies; they reorder no arithmetic).

``parallel=True`` itself is not an option for these kernels: loading any function compiled with
it starts Numba's thread pool, which a single simulation, the simulated robot and the runtime
must not carry (nor into a ``fork()``).

The passes use Numba's compiler API (``numba.core.compiler``, ``compiler_machinery``,
``ir_utils``). If a Numba release moves them, :data:`PROPAGATES_COPIES` is False and :func:`kernel`
is plain ``njit``: the results are the same, the loop slower (a test fails on that release).
"""

from __future__ import annotations

import inspect

from numba import njit

from pkmctl import compile_cache as _compile_cache  # noqa: F401  (its locators before any kernel is cached)

__all__ = ["PROPAGATES_COPIES", "kernel"]

try:
    from numba.core import postproc
    from numba.core.compiler import CompilerBase, DefaultPassBuilder
    from numba.core.compiler_machinery import FunctionPass, register_pass
    from numba.core.ir_utils import (
        apply_copy_propagate,
        build_definitions,
        copy_propagate,
        get_name_var_table,
        restore_copy_var_names,
        simplify_CFG,
    )
    from numba.core.typed_passes import NopythonRewrites, PreLowerStripPhis

    _MERGE = PreLowerStripPhis._simplify_conditionally_defined_variable
except (ImportError, AttributeError):  # pragma: no cover - a Numba that moved its compiler API
    CompilerBase = None


if CompilerBase is not None:

    @register_pass(mutates_CFG=True, analysis_only=False)
    class MergeConditionalVersions(FunctionPass):
        """Undo SSA's versions of a variable assigned on several paths (as ``parallel=True`` does)."""

        _name = "pkmctl_merge_conditional_versions"

        def __init__(self):
            FunctionPass.__init__(self)

        def run_pass(self, state):
            if state.func_ir.generator_info is not None:  # generators keep Numba's own pipeline
                return False
            _MERGE(PreLowerStripPhis(), state.func_ir)
            _refresh(state)
            return True

    @register_pass(mutates_CFG=True, analysis_only=False)
    class PropagateCopies(FunctionPass):
        """Copy propagation on the typed IR (twice, as ``parallel=True`` does), without its dead-code
        removal: that one drops a write into an array it does not know to be a view (one returned by
        a call, say) when the name is not read again."""

        _name = "pkmctl_propagate_copies"

        def __init__(self):
            FunctionPass.__init__(self)

        def run_pass(self, state):
            if state.func_ir.generator_info is not None:
                return False
            for _ in range(2):
                blocks = state.func_ir.blocks
                copies, _ = copy_propagate(blocks, state.typemap)
                saved = apply_copy_propagate(blocks, copies, get_name_var_table(blocks), state.typemap,
                                             state.calltypes)
                restore_copy_var_names(blocks, saved, state.typemap)
                state.func_ir.blocks = simplify_CFG(state.func_ir.blocks)
            _refresh(state)
            return True

    def _refresh(state) -> None:
        """The IR's definitions and variable lifetimes after a pass changed it."""
        state.func_ir._definitions = build_definitions(state.func_ir.blocks)
        postproc.PostProcessor(state.func_ir).run(emit_dels=False)

    class KernelCompiler(CompilerBase):
        """Numba's nopython pipeline with :class:`MergeConditionalVersions` and :class:`PropagateCopies`."""

        def define_pipelines(self):
            pm = DefaultPassBuilder.define_nopython_pipeline(self.state)
            pm.add_pass_after(MergeConditionalVersions, PreLowerStripPhis)
            pm.add_pass_after(PropagateCopies, NopythonRewrites)
            pm.finalize()
            return [pm]

    _OPTIONS = {"cache": True, "pipeline_class": KernelCompiler}
else:  # pragma: no cover
    _OPTIONS = {"cache": True}

PROPAGATES_COPIES = CompilerBase is not None
"""Whether :func:`kernel` runs the copy-propagation passes on this Numba."""


def kernel(*signature, **options):
    """``numba.njit`` with the on-disk cache and :class:`KernelCompiler`; a decorator.

    Use as ``@kernel``, ``@kernel()`` or ``@kernel(SIGNATURE)``, like ``njit``.

    Parameters
    ----------
    *signature
        Numba signature(s) to compile eagerly, as for ``njit``; none compiles on first call.
    **options
        Further ``njit`` options (e.g. ``error_model``; ``cache=False`` to compile in memory only).
    """
    if len(signature) == 1 and inspect.isfunction(signature[0]) and not options:
        return njit(**_OPTIONS)(signature[0])
    return njit(*signature, **{**_OPTIONS, **options})
