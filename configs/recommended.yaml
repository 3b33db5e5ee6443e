# What a careful engineer would run with the paper's method (DESIGN.md §5): the same beam as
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
    kind: prbs                   # where the bang-bang pulse has spectral zeros at k/width and little above
    amplitude: 0.1               # 20 Hz. N m: the tip moves ~1 m over the 6 s (the rigid body random-walks)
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
  decimation_filter: causal      # the FIR applied causally to u and y alike (DESIGN.md §4: a zero-phase filter
                                 # gave a spurious pole beyond -1 with integrators on a steel beam). Here both
                                 # work: order 18 fits 99.50 % causal, 99.68 % zero-phase; plain subsampling
                                 # aliases the noise: 81 % (docs/identification.md)
  normalize: true                # u and y in [-1, 1] as the paper; scales go to model.json
  validation: experiment         # free run from rest on simulate.validation: the manoeuvre the controller
                                 # will make, on data the estimation never saw. (split would validate on
                                 # the PRBS record's second half, a random walk far from rest.)
  orders: [10, 12, 14]           # degree of A' and B (A has 2 more). Each flexible mode needs 2 poles; the
                                 # truncated higher modes and the filter need spare ones: order 10 fits 84 %,
                                 # 12 93 %, 14 99.2 % (16-20: 99.4-99.8 %). The sweep stops at 14 (na = 16):
                                 # the tune stage's fast step cost (δ-form doubling) returns inf for stable
                                 # loops at na ≥ 18 on this 4 ms model (step_cost_lfilter gives finite costs)
  delay: 1                       # nk = 1: the PID loop needs a strictly proper plant (no b0)
  integrators: 2                 # A = (1 - q^-1)^2 A': the rigid body's double integrator is built in, so it
                                 # can't split into a pole above 1 (plain ARX: |z| 1.0013-1.0019 here)
  forgetting_factor: 1.0         # a time-invariant plant: no forgetting
  initial_covariance: exact      # RLS from the batch solution of its first rows: least squares on all data.
                                 # P(0) = 1e6 I moves the coefficients by 4-15 % here (cond(Φ) up to 1e5)
  select: fit_percent            # the order whose free run fits the validation experiment best: the
                                 # controller is tuned on the model's simulated response

tune:
  model_order: best              # the order picked by identify
  filter_coefficient: 10.0       # N, 1/s: derivative filter corner 1.6 Hz, well below the first mode
                                 # (13.3 Hz). With MATLAB's default N = 100 (corner 16 Hz) the filter's
                                 # phase lead at the first mode destabilises it on the FD beam: on a
                                 # 5x5x5 grid over the box below (this config's order-16 model and FD
                                 # beam), 75 of 125 gain triples have a growing ~13 Hz closed-loop pole at
                                 # N = 100, none at N = 10 (its 63 unstable triples are slow rigid-body
                                 # instabilities the model shows too). N·Ts = 0.04 < 2
  bounds:                        # normalised units (u_scale 0.177 N m: the 0.1 N m PRBS's peak after the
                                 # decimation filter; y_scale 1.06 m: the PRBS record's largest tip excursion,
                                 # so a unit step moves the tip 1.06 m). The MSE optimum of eq. 25 sits on the
                                 # box's edge (Ki and Kd end on their bounds), so the box sets the bandwidth.
                                 # The step's torque peaks at (Kp + Kd·N)·u_scale, the first sample: Kd ≤ 0.2
                                 # keeps it at 0.46 N m (the box Kp ≤ 3, Ki ≤ 1, Kd ≤ 1 gives Kp ≈ 0.04, Ki = 0,
                                 # Kd = 1: 1.77 N m and 0.17 m of tip deflection on the FD beam, for 3 %
                                 # overshoot and 1.3 s settling). Ki ≥ 0.01 keeps integral action: the MSE
                                 # optimum puts Ki on its lower bound (0 in that box: a PD).
                                 # With this box (seed 1) GA and PSO rise in 0.62 s and overshoot 56 % on the
                                 # FD beam, within 0.001 s and 0.3 % of the model, and neither settles into
                                 # 2 % within the 10 s horizon. y_scale, hence the step in metres, changes
                                 # with the seed's PRBS (seeds 2-5: y_scale 0.20-1.57 m, rise 0.31-0.67 s,
                                 # overshoot 15-66 %; seed 3 selects order 12)
    kp: [0, 1]
    ki: [0.01, 1]
    kd: [0, 0.2]
  horizon: 10.0                  # s: as Figs. 13 and 15, 2 500 steps at 4 ms (the seed-1 loops do not settle
                                 # into 2 % within it: see the bounds)
  reference: 1.0                 # unit step in normalised output units (≈ y_scale metres at the tip)
  cost: mse                      # eq. 25, so the two configs compare
  optimizers: [ga, pso]
  ga: {population: 50, generations: 100, crossover_rate: 0.8, mutation_rate: 0.2, elite: 1}   # 100 iterations (Sec. 4.1)
  pso: {particles: 50, iterations: 100, c1: 2.0, c2: 2.0, inertia: [0.9, 0.4]}              # c1 + c2 = 4 (Sec. 3.2.1)

evaluate:
  # Fig. 14's repeating sequence: a sawtooth from 0 to 2 every 2 s (the Simulink default), here
  # scaled by gain 0.1: 0 to 0.2 normalised units, i.e. up to 0.068 N m of hub torque, 20 % of
  # the 0.34 N m manoeuvre - a realistic load or friction disturbance. At gain 1
  # (0.68 N m, twice the manoeuvre torque) it swamps the step: the tip is pushed 7 normalised
  # units (3.6 m of arc) off the reference, which says nothing about the controllers. Even at 0.1 the
  # MSE-tuned loops (Ki at its lower bound) deviate 0.71 units (0.36 m) at peak: eq. 25 tunes for
  # step tracking, not for load rejection.
  disturbance: {kind: repeating_sequence, times: [0.0, 2.0], values: [0.0, 2.0], start: 0.0, gain: 0.1}
  plants: [model, fd]            # both: a controller tuned on the model must also work on the beam
  settling_band: 0.02            # MATLAB stepinfo's 2 %
  rise_limits: [0.1, 0.9]        # MATLAB stepinfo's 10-90 %
