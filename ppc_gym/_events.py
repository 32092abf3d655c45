"""The event codes the compiled loop returns (`ppc_gym._kernels.run_ppc`: the first step that ends a chunk)
and their names: a module of their own below both the kernels and `ppc_gym.compiled`, which loads them (the
kernels read the codes, and compiled re-exports them, without importing each other both ways)."""

NONE, BOUND, DOMAIN, CONTACT, HALT, NONFINITE = 0, 1, 2, 3, 4, 5
CAUSES = {NONE: None, BOUND: "bound", DOMAIN: "domain", CONTACT: "contact", HALT: "halt", NONFINITE: "nonfinite"}
