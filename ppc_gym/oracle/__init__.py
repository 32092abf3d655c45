"""The physical limit of a start-up: the smallest worst |e|/w1 that *any* torque sequence within the
effort limits can reach, bracketed from above and below.

The arm starts at rest at q_d(0) while the reference is already at full speed, so every controller
lags at first. Over a start-up window (default: judged from t_u = 0.1 s to 0.4 s) this module finds

* an upper bound: a minimax trajectory optimisation, IPOPT (through casadi, limited-memory Hessian)
  then a trust-region SLP (HiGHS) that polishes its point and decides convergence (no decrease left
  within the trust region); the optimal torques are replayed through the project's `Plant` and the
  replayed worst |e|/w1 is the reported upper bound (a torque sequence that achieves it was run);
* a lower bound where one can be had cheaply and validly: where the discrete dynamics are affine
  (one joint of constant inertia, say) the problem is a linear program and its global optimum is
  exact; on an arm with gravity, Coriolis terms and a shape-dependent inertia no cheap relaxation is
  valid and nonzero (docs/oracle.md says why), and the bound is 0. What the upper bound then has
  instead is evidence: the SLP's certificate of a local optimum and, with `multistart`, the cold and
  the warm starts' values side by side.

Several payloads are solved from the heaviest down, each warm from the previous payload's optimum
(continuation in the payload): that converges where IPOPT's cold start does not (Case 1 at 1.2 kg) and
takes a fraction of its iterations.

The optimisation is direct collocation with the exact discrete dynamics: the variables are the
normalised errors x_k = (q_k - q_d,k)/w1 at every physics step; velocities and accelerations follow
from the integrator's kinematics (v_k = (q_k - q_{k-1})/dt, a_k = (v_{k+1} - v_k)/dt, which MuJoCo's
semi-implicit Euler and implicitfast steps obey exactly) and the torque of step k is
mj_inverse(q_k, v_k, a_k) with the discrete-inverse flag, which reproduces mj_step to rounding. The
problem is: minimise the worst ratio chi subject to -chi <= x_kj <= chi on the judged steps and
|tau_kj| <= effort limit. With a command delay the plant applies the previous command, so the first
applied torque is zero and command k is the torque applied at step k + 1.

Results are cached on disk per task, payload and settings (like the planning cache).

The package's modules, in that order (each imports only those before it): `problem` (the collocation
problem, `Limit`), `solve` (IPOPT and the SLP), `bounds` (the replay and the lower bound), `cache`, `limits`
(`limit_on_plant`, `physical_limits`), `rows` (the comparison's rows). Every name stays importable from
`ppc_gym.oracle` itself.
"""

from __future__ import annotations

from ppc_gym.design import T_END, T_U  # noqa: F401  (the judged window, s; read here by their old names)
from ppc_gym.oracle.problem import (  # noqa: F401
    Limit,
    StartupProblem,
    _casadi,
    _torque_function,
)
from ppc_gym.oracle.solve import (  # noqa: F401
    IPOPT_TOL,
    LP_OPTIONS,
    MAX_ITER,
    RANDOM_START_W1,
    SLP_MAX_ITER,
    SLP_RADIUS,
    SLP_TOL,
    VIOLATION_TOL,
    WARM_MAX_ITER,
    _hold_still,
    _random_start,
    solve_slp,
    solve_upper,
)
from ppc_gym.oracle.bounds import (  # noqa: F401
    AFFINE_SAMPLES,
    AFFINE_SPEED,
    AFFINE_TOL,
    _dynamics_affine,
    _inverse_terms,
    linearised_limit,
    lower_bound,
    replay_errors,
)
from ppc_gym.oracle.cache import (  # noqa: F401
    ORACLE_FORMAT,
    _cached,
    _key_options,
    _nearest_cached,
    _read_entry,
    cache_key,
    cache_path,
)
from ppc_gym.oracle.limits import (  # noqa: F401
    _check_window,
    _errors_of,
    _optimise,
    limit_on_plant,
    physical_limit,
    physical_limits,
)
from ppc_gym.oracle.rows import (  # noqa: F401
    format_limit,
    limit_rows,
)
