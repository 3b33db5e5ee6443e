# What a careful engineer would run with the paper's method (docs/contract.md §5): the same beam as
# configs/paper.yaml, but an informative excitation, a separate validation experiment (the paper's
# manoeuvre), a model structure that knows the rigid-body double integrator, identification at a sample
# time a controller can use, realistic noise and damping, and every controller checked on the FD beam.
name: recommended
seed: 1                          # one seed drives the excitation, the noise draws, GA and PSO

simulate:
  beam:                          # the same aluminium laboratory beam as configs/paper.yaml
    length: 0.9                  # m
    width: 0.019008              # m
    thickness: 0.0032004         # m, bending direction
    youngs_modulus: 71e9         # Pa, aluminium
    density: 2710                # kg/m^3, aluminium
  hub_inertia: 5.8598e-4         # kg m^2, the rig's motor hub
  payload_mass: 0.0              # kg, no payload (as the paper)
  damping_ratio: 0.01            # 1 % modal damping: a bare aluminium beam in air has ~0.5-2 %;
                                 # zero damping makes the FD plant's modes ring forever in closed loop
  sections: 20                   # 20 FD segments: the first three modes of the discretised beam are
                                 # 13.25, 34.83 and 63.49 Hz (summary.json, this config)
  time_step: 2.0e-5              # s: λ² ≈ 0.0022, far inside the explicit scheme's 0.25 limit, and
                                 # a small time-discretisation error (ωΔt ≈ 0.008 at the third mode)
  duration: 6.0                  # s of estimation experiment: 1 500 samples at 4 ms, 53 per parameter of
                                 # the largest order below (A' and B of degree 14)
  torque:                        # estimation input: a PRBS excites every mode up to 100 Hz about equally,
    kind: prbs                   # where the bang-bang pulse has spectral zeros at k/width and little above 20 Hz
    amplitude: 0.1               # N m: the rigid body random-walks, the tip moves ~1 m over the 6 s. Validation
                                 # fit (order 14), seeds 1-4: 99.25, 96.29, 98.67, 95.37 %; at 0.2 N m (twice the
                                 # signal-to-noise) seeds 1-5 give 99.84, 98.72, 99.50, 98.38, 99.29 %
    clock: 0.004                 # s: on the 4 ms identification grid; flat within 3 dB to 0.4/clock = 100 Hz,
                                 # past the third mode (63.5 Hz)
    start: 0.1                   # s of rest, so the data start at equilibrium
  output_noise_std: 0.0005       # m: 0.05-0.1 % of the tip swing, a good tip sensor (laser or camera)
  hub_angle_noise_std: 3.0e-5    # rad: a 16-bit encoder's quantisation (2π/65536/√12); only the hub angle
                                 # and the tip deflection carry it, not the identified tip displacement
  validation:                    # a separate experiment from rest, its own noise draw: the paper's manoeuvre,
    torque: {kind: bang_bang, amplitude: 0.3, start: 0.1, width: 0.275}   # the motion the controller must make
    duration: 3.0                # s: the 0.65 s manoeuvre and 2.35 s of free vibration

identify:
  input: torque                  # u: hub torque
  output: tip_displacement       # y: tip position, the controlled variable of the tune stage
  decimate: 200                  # 20 µs x 200 = 4 ms: Nyquist 125 Hz is 2x the third mode (63.5 Hz), and
                                 # 4 ms is a realistic controller rate
  decimation_filter: causal      # the FIR applied causally to u and y alike (docs/contract.md §4: a zero-phase filter
                                 # gave a spurious pole beyond -1 with integrators on a steel beam). Here both
                                 # work: order 14 fits 99.25 % causal, 99.10 % zero-phase; plain subsampling
                                 # aliases the noise: 82 % (docs/identification.md)
  normalize: true                # u and y in [-1, 1] as the paper; scales go to model.json
  validation: experiment         # free run from rest on simulate.validation: the manoeuvre the controller
                                 # will make, on data the estimation never saw. (split would validate on
                                 # the PRBS record's second half, a random walk far from rest.)
  orders: [10, 12, 14]           # degree of A' and B (A has 2 more). Each flexible mode needs 2 poles; the
                                 # truncated higher modes and the filter need spare ones: order 10 fits 87 %,
                                 # 12 93 %, 14 99.25 % (16, 18: 99.45, 99.56 %). The sweep stops at 14 (na = 16):
                                 # 16 and 18 add 0.2-0.3 points of fit for 4 more parameters each. Both can be
                                 # tuned (the robust tuning simulates any order; the paper path's δ-form step
                                 # cost, which called every loop unstable at na >= 18 on this 4 ms model, now
                                 # simulates the loops its regressor form finds stable: docs/tuning.md)
  delay: 1                       # nk = 1: the PID loop needs a strictly proper plant (no b0)
  integrators: 2                 # A = (1 - q^-1)^2 A': the rigid body's double integrator is built in, so it
                                 # can't split into a pole above 1 (plain ARX, orders 10-14: |z| 1.0004-1.0008)
  forgetting_factor: 1.0         # a time-invariant plant: no forgetting
  initial_covariance: exact      # RLS from the batch solution of its first rows: least squares on all data.
                                 # P(0) = 1e6 I moves them by 2.5 / 17 / 45 % at orders 10 / 12 / 14 (cond(Φ)
                                 # 5.8e3 / 1.2e4 / 2.3e4)
  select: fit_percent            # the order whose free run fits the validation experiment best: the
                                 # controller is tuned on the model's simulated response

tune:
  # The engineering path for control (docs/contract.md: a constrained 2-DOF controller checked on FD
  # beams that differ from the nominal one). docs/tuning.md gives the measured figures.
  model_order: best              # the order picked by identify
  controller: pid2dof            # set-point weight b on P, derivative on the measurement: no kick
                                 # on the step, and integral action is kept for load rejection
  filter_coefficient: 10.0       # N, 1/s: derivative filter corner 1.6 Hz, below the first mode
                                 # (13.3 Hz). N·Ts = 0.04 < 2
  notch:                         # at the first identified mode (model.json modes), in the feedback
    enabled: true                # path: without it Ms peaks at that mode on the ζ = 0.002 beams
    mode: 1                      # (reached through the derivative path) and no search met Ms ≤ 2
    zeta_zero: 0.05              # with 3 s settling there (docs/tuning.md); zeros damped 0.05 (depth),
    zeta_pole: 0.5               # poles 0.5 (width: covers the 20 g payload's lower first mode)
  bounds:                        # normalised units (u_scale 0.177 N m, y_scale 1.06 m); wide enough
    kp: [0, 8]                   # that no gain of the constrained optimum sits on an edge
    ki: [0, 8]
    kd: [0, 3]
    b: [0, 2]
  horizon: 8.0                   # s: well past the 3 s settling target, so a loop that has barely
                                 # moved is not counted as settled (settling is measured around the
                                 # steady-state value r, never around the last sample)
  reference: 1.0                 # unit step in normalised output units
  cost: itae                     # ITAE of the step error …
  load_disturbance: {amplitude: 0.2, weight: 1.0}   # … + IAE of the tip after a 0.035 N m step load
  constraints:                   # on every tuning plant
    overshoot_percent: 5.0
    settling_time: 3.0           # s, 2 % band (settling_band): the target; the cost makes it shorter
    peak_torque: 1.0             # N m, physical hub torque of the step response
    sensitivity_peak: 2.0        # Ms = max |1/(1 + C_fb G)|
  settling_band: 0.02
  plants: [model, fd]            # the identified model and the FD beams below (ZOH at 4 ms)
  variants: {damping_ratio: [0.002, 0.01], payload_mass: [0.0, 0.02]}   # 4 FD beams (product)
  on_bound: error                # a gain on the box's edge means the box, not the spec, chose it
  optimizers: [ga, pso, de]
  ga: {population: 30, generations: 80, crossover_rate: 0.8, mutation_rate: 0.25, elite: 1, selection: tournament,
       crossover: sbx, mutation: polynomial, survival: plus}
                                 # Deb's real-coded GA in place of the paper's operators: binary tournament (feasible
                                 # first, then violation, then cost), simulated binary crossover (eta 15), bounded
                                 # polynomial mutation (eta 20, rate 1/4 = one gene per child) and (mu + lambda)
                                 # survival; twice PSO's and DE's generations. The feasible set is a thin sheet at
                                 # Ms = 2, and its place in these normalised gains scales with y_scale/u_scale, which
                                 # the random PRBS walk sets (0.37-11 over seeds 1-20): eq. 23's step, a fixed 10 % of
                                 # the box, missed it on 11 of 20 seeds; these operators on all 20 (docs/tuning.md)
  pso: {particles: 30, iterations: 40, c1: 1.49618, c2: 1.49618, inertia: [0.7298, 0.4]}
                                 # Clerc & Kennedy's (2002) coefficients, the inertia falling from their 0.7298 to 0.4:
                                 # inside the swarm's order-2 stability region c1 + c2 < 24(1 - w^2)/(7 - 5w) (Poli
                                 # 2009) at every update. The paper's c1 = c2 = 2, w 0.9 -> 0.4 is outside it for 31 of
                                 # its 39 updates (w > 0.49), so 40 iterations end before the swarm settles:
                                 # over seeds 1-20 feasible 20/20 (was 16/20), median 1.8 % above the best known cost
                                 # (was 7.0 % over the 16), no gain on a bound (was 1) (docs/tuning.md)
  de: {population: 30, generations: 40, recombination: 0.9}
                                 # CR 0.9, a high CR as advised for non-separable problems (Ronkkonen, Kukkonen &
                                 # Price 2005), for scipy's 0.7: the mutant's direction survives the binomial
                                 # crossover, and the Ms sheet is not aligned with the gain axes. Seeds 1-20: median
                                 # 1.4 % above the best known cost (was 6.7 %), largest 6.8 % (was 116 %)

evaluate:
  # Fig. 14's repeating sequence: a sawtooth from 0 to 2 every 2 s (the Simulink default), here
  # scaled by gain 0.1: up to 0.1996 normalised units (the last sample before each reset), i.e.
  # 0.035 N m of hub torque at this config's u_scale 0.1766 N m (report.json disturbance.peak_torque),
  # 12 % of the 0.3 N m manoeuvre - a realistic load or friction disturbance. The loops tuned here
  # (ITAE + load IAE) deviate 0.026-0.031 units (27-33 mm of tip on the FD beam) at peak. The loop
  # is linear: gain 1 (0.35 N m) scales that ten-fold. The disturbance is in normalised units, so
  # its N m follow u_scale, i.e. the estimation excitation (simulate.torque).
  disturbance: {kind: repeating_sequence, times: [0.0, 2.0], values: [0.0, 2.0], start: 0.0, gain: 0.1}
  plants: [model, fd]            # both: a controller tuned on the model must also work on the beam
  settling_band: 0.02            # MATLAB stepinfo's 2 %
  rise_limits: [0.1, 0.9]        # MATLAB stepinfo's 10-90 %
  variants: {damping_ratio: [0.002, 0.01], payload_mass: [0.0, 0.02]}   # robustness table: the tuning variants
