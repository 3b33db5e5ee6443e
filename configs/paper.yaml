# The paper's setting, as faithfully as the paper allows (Gol Zardian, Mat Darus & Miveh).
# Where the paper is silent, each value below says why it was chosen (docs/contract.md §5).
name: paper
seed: 1                          # one seed drives the output noise, GA and PSO

simulate:
  # The aluminium laboratory beam used throughout the Tokhi / Mat Darus line of work that
  # the paper's FD data come from (Yatim & Darus 2012): 900 x 19.008 x 3.2004 mm.
  beam:
    length: 0.9                  # m
    width: 0.019008              # m
    thickness: 0.0032004         # m, bending direction
    youngs_modulus: 71e9         # Pa, aluminium
    density: 2710                # kg/m^3, aluminium
  hub_inertia: 5.8598e-4         # kg m^2, the rig's motor hub in the same references
  payload_mass: 0.0              # kg; the paper neglects payload changes (Sec. 2.1)
  damping_ratio: 0.0             # the paper's PDE (eq. 2) has no damping
  sections: 20                   # the usual 20 FD segments of these studies
  time_step: 2.0e-5              # s: the paper's 0.02 ms sampling period (λ² ≈ 0.0022, stable)
  duration: 2.75372              # s: 137 686 samples at 20 µs, so a half split gives the paper's 68 843
  torque:                        # bang-bang input of Fig. 4 (amplitude and timing not given)
    kind: bang_bang
    amplitude: 0.3               # N m: moves the tip by tens of cm, a typical manoeuvre of this rig
    start: 0.1                   # s of rest before the manoeuvre, so the data start at equilibrium
    width: 0.275                 # s per half (not given). The pulse spectrum ∝ sin²(πfT)/f is zero at
                                 # f = k/T: 0.3 s put a zero at 13.33 Hz, on mode 1 (13.25 Hz), leaving
                                 # 0.08 mm of mode-1 tip vibration after the pulse. At 0.275 s f·T = 3.64,
                                 # 9.58, 17.46 for modes 1-3, far from integers: 10.8, 2.8, 0.70 mm
                                 # (flexid.beam, undamped). The manoeuvre ends at 0.65 s, leaving free
                                 # vibration to identify
  output_noise_std: 0.0          # m: the paper identifies from noise-free simulated data
  hub_angle_noise_std: 0.0       # rad: nor does it model an encoder
  # no simulate.validation: the paper validates on the second half of the same record

identify:
  input: torque                  # u: bang-bang torque (Sec. 2.3)
  output: tip_displacement       # y: tip position (Fig. 5)
  decimate: 1                    # the paper identifies at the full 0.02 ms rate
  decimation_filter: zero_phase  # (unused at decimate 1) 0.1's filter
  normalize: true                # "normalized between -1 and 1" (Sec. 2.3)
  split: 0.5                     # half estimates, half validates
  orders: [2, 4, 6, 8]           # Table 1
  delay: 1                       # nk = 1, b0 = 0 (eqs. 5-9)
  integrators: 0                 # plain ARX: the paper builds nothing in (its eq. 16 has a pole at z = 1 by fit)
  validation: split              # the paper's procedure: the second half of the same record. It is the beam
                                 # coasting after the manoeuvre, so the free-run fit mostly measures how the
                                 # initial state and the rigid-body drift propagate (-4 076 %, docs/identification.md)
  initial_state: measured        # the free run starts from the measured samples before the validation half (0.1)
  forgetting_factor: 1.0         # not given; 1 = ordinary least squares on all data
  initial_covariance: 1.0e+6     # P(0) = 1e6 I, the textbook choice (not given). It is a ridge of 1e-6 on the
                                 # normalised normal equations, and at 20 µs ΦᵀΦ has eigenvalues down to 1e-11,
                                 # so for orders 4-8 the prior, not the data, fixes most coefficients
                                 # (model.json: sweep[].batch_ls_relative_difference ≈ 1; docs/identification.md)
  select: mse_one_step           # Table 1 ranks orders by this MSE

tune:
  model_order: best              # the order picked by identify (the paper: 2)
  controller: pid                # eq. 24 (error-driven P, I and filtered D); no notch
  filter_coefficient: 100.0      # N, 1/s: MATLAB's default PID block N; N·Ts = 0.002 < 2
  bounds:                        # not given; wide enough for the paper's ~2.5 s rise times
    kp: [0, 10]
    ki: [0, 10]
    kd: [0, 1]
  horizon: 10.0                  # s: Figs. 13 and 15 show 10 s of step response
  reference: 1.0                 # unit step in normalised output units
  cost: mse                      # eq. 25, no load term and no constraints (the paper states none)
  plants: [model]                # the paper tunes on the identified model only
  on_bound: warn                 # the paper's gains are reported wherever they end (here: on the box)
  optimizers: [ga, pso]
  ga: {population: 50, generations: 100, crossover_rate: 0.8, mutation_rate: 0.2, elite: 1}   # 100 iterations (Sec. 4.1)
  pso: {particles: 50, iterations: 100, c1: 2.0, c2: 2.0, inertia: [0.9, 0.4]}              # c1 + c2 = 4 (Sec. 3.2.1)

evaluate:
  # Fig. 14's repeating sequence: a sawtooth from 0 to 2 every 2 s (the Simulink default).
  disturbance: {kind: repeating_sequence, times: [0.0, 2.0], values: [0.0, 2.0], start: 0.0, gain: 1.0}
  plants: [model, fd]            # the paper tests on the model only; fd is the check it skipped
  settling_band: 0.02            # MATLAB stepinfo's 2 %
  rise_limits: [0.1, 0.9]        # MATLAB stepinfo's 10-90 %
