"""A compiled fixed-structure integrator for integrated flights: DOP853 with event location.

An integrated flight (``Equations.flow``) is ``x' = f(x)`` from the take-off state until the
guard ``phi(x, u)`` first crosses from ``< 0`` to ``>= 0`` (negative in flight, 0 at the impact),
within ``max_flight_time``. :func:`integrate` steps Dormand and Prince's embedded Runge-Kutta
pair of order 8 (error estimators of orders 5 and 3, Hairer's DOP853, the algorithm and step
control of :class:`scipy.integrate.DOP853`, the fallback of :mod:`parkour_gym.symbolic`): after
each accepted step it evaluates the guard, and on a sign change it builds the step's 7th-order
dense output and locates the crossing on it by a bracketed Illinois iteration to a few rounding
errors, as ``solve_ivp(events=..., direction=1, terminal=True)`` does. The same call integrates
the variational equation ``Phi' = Df(x) Phi``, ``Phi(0) = I`` (``y = [x, Phi row-major]``, the
step control over all ``n + n^2`` components, as the fallback) to a fixed time.

The functions use only floats, loops and arrays, and call two functions that the generated
module defines for its system (:func:`parkour_gym.codegen.integrated.integrated_sources`):

* ``_rhs(y, P, out)``: ``f(x)`` into ``out[:n]`` and, when ``len(y) == n + n^2``, ``Df(x) Phi``
  into ``out[n:]``;
* ``_event(y, U, P)``: the guard at the state ``y[:n]`` and the inputs ``U`` (shape ``(M,)``).

The generated compiled modules copy this source under ``@njit``
(:func:`integrator_source`); ``P`` is the tuple of the system's parameters.
"""

# ruff: noqa: F821 (``_rhs`` and ``_event`` are the generated module's)

import math

import numpy

#: The local error tolerances, those of the fallback (``parkour_gym.symbolic``'s
#: ``INTEGRATION_RTOL`` and ``INTEGRATION_ATOL``; a test checks they agree).
_RTOL, _ATOL = 1e-11, 1e-12

#: scipy's step-size control: a safety factor and the bounds of one step's change.
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0

#: The step size's error exponent, ``-1 / (1 + the error estimator's order 7)``.
_ERROR_EXPONENT = -1.0 / 8.0

# The DOP853 tableau (E. Hairer, S. P. Norsett, G. Wanner, "Solving Ordinary Differential
# Equations I", Sec. II.10; the values of scipy.integrate._ivp.dop853_coefficients): 12 stages,
# the first-same-as-last stage 13, and stages 14-16 of the dense output.

_RK_N_STAGES = 12
_RK_N_STAGES_EXTENDED = 16
_RK_INTERPOLATOR_POWER = 7

_RK_C = numpy.array([0.0,
              0.526001519587677318785587544488e-01,
              0.789002279381515978178381316732e-01,
              0.118350341907227396726757197510,
              0.281649658092772603273242802490,
              0.333333333333333333333333333333,
              0.25,
              0.307692307692307692307692307692,
              0.651282051282051282051282051282,
              0.6,
              0.857142857142857142857142857142,
              1.0,
              1.0,
              0.1,
              0.2,
              0.777777777777777777777777777778])

_RK_A = numpy.zeros((_RK_N_STAGES_EXTENDED, _RK_N_STAGES_EXTENDED))
_RK_A[1, 0] = 5.26001519587677318785587544488e-2

_RK_A[2, 0] = 1.97250569845378994544595329183e-2
_RK_A[2, 1] = 5.91751709536136983633785987549e-2

_RK_A[3, 0] = 2.95875854768068491816892993775e-2
_RK_A[3, 2] = 8.87627564304205475450678981324e-2

_RK_A[4, 0] = 2.41365134159266685502369798665e-1
_RK_A[4, 2] = -8.84549479328286085344864962717e-1
_RK_A[4, 3] = 9.24834003261792003115737966543e-1

_RK_A[5, 0] = 3.7037037037037037037037037037e-2
_RK_A[5, 3] = 1.70828608729473871279604482173e-1
_RK_A[5, 4] = 1.25467687566822425016691814123e-1

_RK_A[6, 0] = 3.7109375e-2
_RK_A[6, 3] = 1.70252211019544039314978060272e-1
_RK_A[6, 4] = 6.02165389804559606850219397283e-2
_RK_A[6, 5] = -1.7578125e-2

_RK_A[7, 0] = 3.70920001185047927108779319836e-2
_RK_A[7, 3] = 1.70383925712239993810214054705e-1
_RK_A[7, 4] = 1.07262030446373284651809199168e-1
_RK_A[7, 5] = -1.53194377486244017527936158236e-2
_RK_A[7, 6] = 8.27378916381402288758473766002e-3

_RK_A[8, 0] = 6.24110958716075717114429577812e-1
_RK_A[8, 3] = -3.36089262944694129406857109825
_RK_A[8, 4] = -8.68219346841726006818189891453e-1
_RK_A[8, 5] = 2.75920996994467083049415600797e1
_RK_A[8, 6] = 2.01540675504778934086186788979e1
_RK_A[8, 7] = -4.34898841810699588477366255144e1

_RK_A[9, 0] = 4.77662536438264365890433908527e-1
_RK_A[9, 3] = -2.48811461997166764192642586468
_RK_A[9, 4] = -5.90290826836842996371446475743e-1
_RK_A[9, 5] = 2.12300514481811942347288949897e1
_RK_A[9, 6] = 1.52792336328824235832596922938e1
_RK_A[9, 7] = -3.32882109689848629194453265587e1
_RK_A[9, 8] = -2.03312017085086261358222928593e-2

_RK_A[10, 0] = -9.3714243008598732571704021658e-1
_RK_A[10, 3] = 5.18637242884406370830023853209
_RK_A[10, 4] = 1.09143734899672957818500254654
_RK_A[10, 5] = -8.14978701074692612513997267357
_RK_A[10, 6] = -1.85200656599969598641566180701e1
_RK_A[10, 7] = 2.27394870993505042818970056734e1
_RK_A[10, 8] = 2.49360555267965238987089396762
_RK_A[10, 9] = -3.0467644718982195003823669022

_RK_A[11, 0] = 2.27331014751653820792359768449
_RK_A[11, 3] = -1.05344954667372501984066689879e1
_RK_A[11, 4] = -2.00087205822486249909675718444
_RK_A[11, 5] = -1.79589318631187989172765950534e1
_RK_A[11, 6] = 2.79488845294199600508499808837e1
_RK_A[11, 7] = -2.85899827713502369474065508674
_RK_A[11, 8] = -8.87285693353062954433549289258
_RK_A[11, 9] = 1.23605671757943030647266201528e1
_RK_A[11, 10] = 6.43392746015763530355970484046e-1

_RK_A[12, 0] = 5.42937341165687622380535766363e-2
_RK_A[12, 5] = 4.45031289275240888144113950566
_RK_A[12, 6] = 1.89151789931450038304281599044
_RK_A[12, 7] = -5.8012039600105847814672114227
_RK_A[12, 8] = 3.1116436695781989440891606237e-1
_RK_A[12, 9] = -1.52160949662516078556178806805e-1
_RK_A[12, 10] = 2.01365400804030348374776537501e-1
_RK_A[12, 11] = 4.47106157277725905176885569043e-2

_RK_A[13, 0] = 5.61675022830479523392909219681e-2
_RK_A[13, 6] = 2.53500210216624811088794765333e-1
_RK_A[13, 7] = -2.46239037470802489917441475441e-1
_RK_A[13, 8] = -1.24191423263816360469010140626e-1
_RK_A[13, 9] = 1.5329179827876569731206322685e-1
_RK_A[13, 10] = 8.20105229563468988491666602057e-3
_RK_A[13, 11] = 7.56789766054569976138603589584e-3
_RK_A[13, 12] = -8.298e-3

_RK_A[14, 0] = 3.18346481635021405060768473261e-2
_RK_A[14, 5] = 2.83009096723667755288322961402e-2
_RK_A[14, 6] = 5.35419883074385676223797384372e-2
_RK_A[14, 7] = -5.49237485713909884646569340306e-2
_RK_A[14, 10] = -1.08347328697249322858509316994e-4
_RK_A[14, 11] = 3.82571090835658412954920192323e-4
_RK_A[14, 12] = -3.40465008687404560802977114492e-4
_RK_A[14, 13] = 1.41312443674632500278074618366e-1

_RK_A[15, 0] = -4.28896301583791923408573538692e-1
_RK_A[15, 5] = -4.69762141536116384314449447206
_RK_A[15, 6] = 7.68342119606259904184240953878
_RK_A[15, 7] = 4.06898981839711007970213554331
_RK_A[15, 8] = 3.56727187455281109270669543021e-1
_RK_A[15, 12] = -1.39902416515901462129418009734e-3
_RK_A[15, 13] = 2.9475147891527723389556272149
_RK_A[15, 14] = -9.15095847217987001081870187138


_RK_B = _RK_A[_RK_N_STAGES, :_RK_N_STAGES]

_RK_E3 = numpy.zeros(_RK_N_STAGES + 1)
_RK_E3[:-1] = _RK_B.copy()
_RK_E3[0] -= 0.244094488188976377952755905512
_RK_E3[8] -= 0.733846688281611857341361741547
_RK_E3[11] -= 0.220588235294117647058823529412e-1

_RK_E5 = numpy.zeros(_RK_N_STAGES + 1)
_RK_E5[0] = 0.1312004499419488073250102996e-1
_RK_E5[5] = -0.1225156446376204440720569753e+1
_RK_E5[6] = -0.4957589496572501915214079952
_RK_E5[7] = 0.1664377182454986536961530415e+1
_RK_E5[8] = -0.3503288487499736816886487290
_RK_E5[9] = 0.3341791187130174790297318841
_RK_E5[10] = 0.8192320648511571246570742613e-1
_RK_E5[11] = -0.2235530786388629525884427845e-1

# First 3 coefficients are computed separately.
_RK_D = numpy.zeros((_RK_INTERPOLATOR_POWER - 3, _RK_N_STAGES_EXTENDED))
_RK_D[0, 0] = -0.84289382761090128651353491142e+1
_RK_D[0, 5] = 0.56671495351937776962531783590
_RK_D[0, 6] = -0.30689499459498916912797304727e+1
_RK_D[0, 7] = 0.23846676565120698287728149680e+1
_RK_D[0, 8] = 0.21170345824450282767155149946e+1
_RK_D[0, 9] = -0.87139158377797299206789907490
_RK_D[0, 10] = 0.22404374302607882758541771650e+1
_RK_D[0, 11] = 0.63157877876946881815570249290
_RK_D[0, 12] = -0.88990336451333310820698117400e-1
_RK_D[0, 13] = 0.18148505520854727256656404962e+2
_RK_D[0, 14] = -0.91946323924783554000451984436e+1
_RK_D[0, 15] = -0.44360363875948939664310572000e+1

_RK_D[1, 0] = 0.10427508642579134603413151009e+2
_RK_D[1, 5] = 0.24228349177525818288430175319e+3
_RK_D[1, 6] = 0.16520045171727028198505394887e+3
_RK_D[1, 7] = -0.37454675472269020279518312152e+3
_RK_D[1, 8] = -0.22113666853125306036270938578e+2
_RK_D[1, 9] = 0.77334326684722638389603898808e+1
_RK_D[1, 10] = -0.30674084731089398182061213626e+2
_RK_D[1, 11] = -0.93321305264302278729567221706e+1
_RK_D[1, 12] = 0.15697238121770843886131091075e+2
_RK_D[1, 13] = -0.31139403219565177677282850411e+2
_RK_D[1, 14] = -0.93529243588444783865713862664e+1
_RK_D[1, 15] = 0.35816841486394083752465898540e+2

_RK_D[2, 0] = 0.19985053242002433820987653617e+2
_RK_D[2, 5] = -0.38703730874935176555105901742e+3
_RK_D[2, 6] = -0.18917813819516756882830838328e+3
_RK_D[2, 7] = 0.52780815920542364900561016686e+3
_RK_D[2, 8] = -0.11573902539959630126141871134e+2
_RK_D[2, 9] = 0.68812326946963000169666922661e+1
_RK_D[2, 10] = -0.10006050966910838403183860980e+1
_RK_D[2, 11] = 0.77771377980534432092869265740
_RK_D[2, 12] = -0.27782057523535084065932004339e+1
_RK_D[2, 13] = -0.60196695231264120758267380846e+2
_RK_D[2, 14] = 0.84320405506677161018159903784e+2
_RK_D[2, 15] = 0.11992291136182789328035130030e+2

_RK_D[3, 0] = -0.25693933462703749003312586129e+2
_RK_D[3, 5] = -0.15418974869023643374053993627e+3
_RK_D[3, 6] = -0.23152937917604549567536039109e+3
_RK_D[3, 7] = 0.35763911791061412378285349910e+3
_RK_D[3, 8] = 0.93405324183624310003907691704e+2
_RK_D[3, 9] = -0.37458323136451633156875139351e+2
_RK_D[3, 10] = 0.10409964950896230045147246184e+3
_RK_D[3, 11] = 0.29840293426660503123344363579e+2
_RK_D[3, 12] = -0.43533456590011143754432175058e+2
_RK_D[3, 13] = 0.96324553959188282948394950600e+2
_RK_D[3, 14] = -0.39177261675615439165231486172e+2
_RK_D[3, 15] = -0.14972683625798562581422125276e+3

#: The scalar constants the copied functions read (printed into the generated modules).
CONSTANTS = ("_RK_N_STAGES", "_RK_N_STAGES_EXTENDED", "_RK_INTERPOLATOR_POWER", "_RTOL", "_ATOL",
             "_SAFETY", "_MIN_FACTOR", "_MAX_FACTOR", "_ERROR_EXPONENT")


def _initial_step(y, f, t_end, P):
    """The first step's size (Hairer's estimate, scipy's ``select_initial_step`` for order 7)
    from ``y`` with ``f = y'``, at most ``t_end``."""
    size = y.shape[0]
    if t_end == 0.0:
        return 0.0
    d0 = 0.0
    d1 = 0.0
    for i in range(size):
        scale = _ATOL + abs(y[i]) * _RTOL
        d0 += (y[i] / scale) ** 2
        d1 += (f[i] / scale) ** 2
    d0 = math.sqrt(d0 / size)
    d1 = math.sqrt(d1 / size)
    h0 = 1e-6 if d0 < 1e-5 or d1 < 1e-5 else 0.01 * d0 / d1
    h0 = min(h0, t_end)
    y1 = numpy.empty(size)
    for i in range(size):
        y1[i] = y[i] + h0 * f[i]
    f1 = numpy.empty(size)
    _rhs(y1, P, f1)
    d2 = 0.0
    for i in range(size):
        scale = _ATOL + abs(y[i]) * _RTOL
        d2 += ((f1[i] - f[i]) / scale) ** 2
    d2 = math.sqrt(d2 / size) / h0
    if d1 <= 1e-15 and d2 <= 1e-15:
        h1 = max(1e-6, h0 * 1e-3)
    else:
        h1 = (0.01 / max(d1, d2)) ** (1.0 / 8.0)
    return min(100.0 * h0, h1, t_end)


def _interpolate(F, y, x, count, out):
    """The interpolant at the step fraction ``x`` in [0, 1]: its first ``count`` components."""
    for i in range(count):
        value = 0.0
        for r in range(_RK_INTERPOLATOR_POWER - 1, -1, -1):
            value += F[r, i]
            if (_RK_INTERPOLATOR_POWER - 1 - r) % 2 == 0:
                value *= x
            else:
                value *= 1.0 - x
        out[i] = y[i] + value


def _locate(F, y, t_old, h, g_old, g_new, n, U, P, x):
    """The guard's crossing in the step ``[t_old, t_old + h]`` with ``g_old < 0 <= g_new``, on the
    dense output: Illinois' safeguarded regula falsi until the bracket is a few rounding errors
    wide. Returns the bracket's upper end (the guard ``>= 0`` there); ``x`` holds the state."""
    lo, hi = t_old, t_old + h
    f_lo, f_hi = g_old, g_new
    side = 0
    for _ in range(200):
        if hi - lo <= 4.0 * 2.220446049250313e-16 * abs(hi):
            break
        t = hi - f_hi * (hi - lo) / (f_hi - f_lo)
        if not lo < t < hi:
            t = 0.5 * (lo + hi)
            if not lo < t < hi:
                break
        _interpolate(F, y, (t - t_old) / h, n, x)
        value = _event(x, U, P)
        if value >= 0.0:
            hi, f_hi = t, value
            if value == 0.0:
                return t
            if side == 1:
                f_lo *= 0.5  # the lower end was kept twice: halve its weight (Illinois)
            side = 1
        else:
            lo, f_lo = t, value
            if side == -1:
                f_hi *= 0.5
            side = -1
    _interpolate(F, y, (hi - t_old) / h, n, x)
    return hi


def integrate(y0, t_end, n, U, P, locate):
    """``y' = _rhs(y)`` from ``y0`` at ``t = 0`` up to ``t_end``, or to the guard's first crossing.

    Args:
        y0: the start, shape ``(n,)`` (the state) or ``(n + n^2,)`` (with ``Phi(0) = I``).
        t_end: the end of the integration (time, > 0; 0 returns ``y0``).
        n: the state's dimension (the guard reads ``y[:n]``).
        U: the impact's inputs, shape ``(M,)`` (the guard's).
        P: the system's parameters (a tuple).
        locate: stop at the first crossing of the guard from ``< 0`` to ``>= 0`` between two
            accepted steps (``solve_ivp``'s terminal event with direction +1).

    Returns:
        ``(status, t, y)``: status 1, the crossing at time ``t`` (``y[:n]`` the state there, on
        the dense output); 0, ``t = t_end`` reached without one; -1, the step size fell below
        the rounding of ``t`` (a non-finite or too stiff flow) at ``t``.
    """
    size = y0.shape[0]
    K = numpy.empty((_RK_N_STAGES_EXTENDED, size))
    F = numpy.empty((_RK_INTERPOLATOR_POWER, size))
    work = numpy.empty(size)
    y = y0.copy()
    y_new = numpy.empty(size)
    x = numpy.empty(n)
    f = numpy.empty(size)
    _rhs(y, P, f)
    h_abs = _initial_step(y, f, t_end, P)
    t = 0.0
    g = _event(y, U, P) if locate else 0.0
    while t < t_end:
        min_step = 10.0 * (numpy.nextafter(t, math.inf) - t)
        if not h_abs >= min_step:  # a NaN estimate too (the comparisons are written so)
            h_abs = min_step
        rejected = False
        while True:
            if not h_abs >= min_step:
                return -1, t, y
            t_new = min(t + h_abs, t_end)
            h = t_new - t
            h_abs = h
            for i in range(size):
                K[0, i] = f[i]
            _rk_step(y, h, K, y_new, P, work)
            error = _error_norm(K, h, y, y_new)
            if error < 1.0:
                factor = _MAX_FACTOR if error == 0.0 else min(
                    _MAX_FACTOR, _SAFETY * error ** _ERROR_EXPONENT)
                if rejected:
                    factor = min(1.0, factor)
                h_abs *= factor
                break
            # a NaN error is rejected too, and shrinks the step until it is below rounding
            factor = _SAFETY * error ** _ERROR_EXPONENT
            h_abs *= factor if factor > _MIN_FACTOR else _MIN_FACTOR
            rejected = True
        if locate:
            g_new = _event(y_new, U, P)
            if g < 0.0 <= g_new:
                _dense_output(y, y_new, h, K, F, P, work)
                T = _locate(F, y, t, h, g, g_new, n, U, P, x)
                for i in range(n):
                    y[i] = x[i]
                return 1, T, y
            g = g_new
        t = t_new
        for i in range(size):
            y[i] = y_new[i]
            f[i] = K[_RK_N_STAGES, i]
    return 0, t, y


def _combination(row, count) -> str:
    """``c_0 * K[0, i] + c_1 * K[1, i] ...`` over the nonzero ``row[:count]`` (exact literals)."""
    terms = [f"{abs(float(c))!r} * K[{j}, i]" for j, c in enumerate(row[:count]) if c != 0.0]
    signs = ["-" if c < 0.0 else "+" for c in row[:count] if c != 0.0]
    text = ("-" if signs[0] == "-" else "") + terms[0]
    for sign, term in zip(signs[1:], terms[1:], strict=True):
        text += f" {sign} {term}"
    return text


def _stage_lines(first, last) -> list[str]:
    """The lines computing the stages ``K[first:last]`` from ``y`` with the step ``h``."""
    lines = []
    for s in range(first, last):
        lines += ["    for i in range(size):",
                  f"        work[i] = y[i] + h * ({_combination(_RK_A[s], s)})",
                  f"    _rhs(work, P, K[{s}])"]
    return lines


def tableau_source(decorator: str = "@_jit") -> str:
    """The step, its error and its dense output with the tableau's nonzero coefficients printed
    in as literals (numba then keeps them in registers and skips the zeros)."""
    step = [decorator, "def _rk_step(y, h, K, y_new, P, work):",
            '    """One DOP853 step of size ``h`` from ``y`` with ``K[0]`` its derivative: ``y_new``,',
            '    and ``K[12]`` the derivative there (the next step\'s first stage)."""',
            "    size = y.shape[0]", *_stage_lines(1, _RK_N_STAGES),
            "    for i in range(size):",
            f"        y_new[i] = y[i] + h * ({_combination(_RK_B, _RK_N_STAGES)})",
            f"    _rhs(y_new, P, K[{_RK_N_STAGES}])"]
    error = [decorator, "def _error_norm(K, h, y, y_new):",
             '    """The step\'s scaled error (accepted below 1): the 5th-order estimate, corrected',
             '    by the 3rd-order one, in the RMS norm over ``atol + rtol max(|y|, |y_new|)``."""',
             "    size = y.shape[0]", "    err5 = 0.0", "    err3 = 0.0",
             "    for i in range(size):",
             "        scale = _ATOL + max(abs(y[i]), abs(y_new[i])) * _RTOL",
             f"        e5 = ({_combination(_RK_E5, _RK_N_STAGES + 1)}) / scale",
             f"        e3 = ({_combination(_RK_E3, _RK_N_STAGES + 1)}) / scale",
             "        err5 += e5 * e5", "        err3 += e3 * e3",
             "    if err5 == 0.0 and err3 == 0.0:", "        return 0.0",
             "    return abs(h) * err5 / math.sqrt((err5 + 0.01 * err3) * size)"]
    dense = [decorator, "def _dense_output(y, y_new, h, K, F, P, work):",
             '    """The coefficients ``F`` (7, size) of the step\'s 7th-order interpolant (three',
             '    more stages, ``K[13:16]``)."""',
             "    size = y.shape[0]", *_stage_lines(_RK_N_STAGES + 1, _RK_N_STAGES_EXTENDED),
             "    for i in range(size):", "        dy = y_new[i] - y[i]", "        F[0, i] = dy",
             "        F[1, i] = h * K[0, i] - dy",
             f"        F[2, i] = 2.0 * dy - h * (K[{_RK_N_STAGES}, i] + K[0, i])"]
    dense += [f"        F[{3 + r}, i] = h * ({_combination(_RK_D[r], _RK_N_STAGES_EXTENDED)})"
              for r in range(_RK_INTERPOLATOR_POWER - 3)]
    return "\n\n\n".join("\n".join(block) for block in (step, error, dense))


def integrator_source(decorator: str = "@_jit") -> str:
    """This module's integrator as source for a generated module: the constants, the printed
    step (:func:`tableau_source`) and the functions, each under ``decorator``."""
    import inspect

    namespace = globals()
    constants = "\n".join(f"{name} = {namespace[name]!r}" for name in CONSTANTS)
    functions = (_initial_step, _interpolate, _locate, integrate)
    sources = [f"{decorator}\n{inspect.getsource(function)}" for function in functions]
    return constants + "\n\n\n" + tableau_source(decorator) + "\n\n\n" + "\n\n".join(sources)
