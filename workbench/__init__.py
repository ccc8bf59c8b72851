"""Navigation-filter design workbench for the double-deck UAV estimator.

The workbench reproduces, checks and extends Filyashkin et al., "Double-deck
estimation of flight-navigation parameters in inertial-satellite navigation
systems for unmanned aerial vehicles": level 1 fuses a gyro vertical (GV) and
an accelerometer vertical (AV) by a mutual-compensation (complementary) scheme,
level 2 estimates the INS coordinate and velocity errors from GNSS.

Architecture (one folder, one layer; dependencies point inwards only, see docs/layout.md)::

    workbench.core        geometry, validation, processes, constants, shared kernels
    workbench.scenario    the scenario loader and the shipped TOMLs
    workbench.models      transfer-function, error and discrete filter models (pure)
    workbench.analysis    exact / frequency-domain / covariance analysis (pure)
    workbench.estimators  level-1 and closed double-deck estimator engines
    workbench.simulation  flight, sensors, GNSS, strapdown, Monte Carlo in the time domain
    workbench.data        readers of real recordings into one Recording type
    workbench.evaluation  replay on recordings, peers, metrics, identification, spectra
    workbench.tools       benchmarks, sweeps, the C export
    workbench.api         the public facade: result objects in SI units
    workbench.shell       CLI and report (calls the library, never the reverse)

``tests/test_layers.py`` checks this order and the absence of import circles.
Nothing is computed, designed or read at import: filters designed from a
scenario's noise (``kf2``) are built at each call from the scenario in use.

Conventions (written once, here)
--------------------------------
Units
    SI and radians everywhere inside the package. Degrees, Hz and dB appear only
    at display, and any name carrying a non-SI unit says so (``_deg``, ``_hz``,
    ``_db``).

Frames
    Body frame FRD (x forward, y right, z down); navigation frame NED (x north,
    y east, z down). Roll ``phi`` is the rotation about body x, pitch ``theta``
    about body y, yaw ``psi`` about body z (aerospace 3-2-1 sequence).

Mapping from the paper's (Russian) convention
    The paper uses x forward, y up, z right; roll gamma about x, pitch
    (v)artheta about z, yaw psi about y.  Hence::

        x_FRD = x_paper          omega_x(ours) =  omega_x(paper)   phi   = gamma
        y_FRD = z_paper          omega_y(ours) =  omega_z(paper)   theta = vartheta
        z_FRD = -y_paper         omega_z(ours) = -omega_y(paper)   psi   = -psi_paper

    The paper's calibration equations ``omega_x ~ d(gamma)/dt`` and
    ``omega_z ~ d(vartheta)/dt * cos(gamma)`` therefore read, in ours,
    ``omega_x ~ d(phi)/dt`` and ``omega_y ~ d(theta)/dt * cos(phi)``.

Noise intensities
    Every white noise ``w`` is described by its two-sided power spectral density
    ``S``: ``E[w(t) w(tau)] = S * delta(t - tau)``.  A discrete white sequence
    of standard deviation ``sigma`` at rate ``f`` corresponds to
    ``S = sigma**2 / f`` (equivalently ``sigma = sqrt(S * f)``).  A datasheet
    noise density ``N`` in unit/sqrt(Hz) is used as ``S = N**2`` (so the angle
    random walk of a gyro with density ``N`` is ``N`` rad/sqrt(s)).

Signs of the level-2 observations
    ``X_SNS = X + zeta_x`` and ``X_INS = X + dX``, so
    ``Z1 = X_INS - X_SNS = dX - zeta_x`` and ``Z2 = dV - zeta_v`` (the paper
    writes ``+zeta``; for one white channel the sign is immaterial, across
    channels it is not).

Randomness
    Every random process takes an explicit seed or ``numpy.random.Generator``.
"""

__version__ = "0.2.0"
