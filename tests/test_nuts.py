"""How the Bayesian predictor runs NUTS here: JAX's compiled code reclaimed near the memory-map
limit."""

from __future__ import annotations


def test_compiled_code_is_reclaimed_only_near_the_memory_map_limit(monkeypatch):
    # The guard against LLVM running out of memory maps after a few dozen fits: it clears
    # JAX's caches above the given share of vm.max_map_count, and only there.
    import builtins
    import io

    import jax

    from sbi_churn.predictors.nuts import reclaim_compiled_code

    cleared = []
    monkeypatch.setattr(jax, "clear_caches", lambda: cleared.append(True))
    real_open = builtins.open

    def fake_proc(limit: int, maps: int):
        def fake_open(path, *args, **kwargs):
            if path == "/proc/sys/vm/max_map_count":
                return io.BytesIO(f"{limit}\n".encode())
            if path == "/proc/self/maps":
                return io.BytesIO(b"m\n" * maps)
            return real_open(path, *args, **kwargs)

        return fake_open

    monkeypatch.setattr(builtins, "open", fake_proc(1000, 400))
    assert reclaim_compiled_code(0.5) is False and not cleared
    monkeypatch.setattr(builtins, "open", fake_proc(1000, 600))
    assert reclaim_compiled_code(0.5) is True and cleared == [True]

    def no_proc(path, *args, **kwargs):  # another platform: no /proc
        if str(path).startswith("/proc/"):
            raise FileNotFoundError(path)
        return real_open(path, *args, **kwargs)

    monkeypatch.setattr(builtins, "open", no_proc)
    assert reclaim_compiled_code(0.0) is False and cleared == [True]
