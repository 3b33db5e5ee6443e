# What a careful engineer would run with the paper's method (DESIGN.md §5): the same beam and
# manoeuvre as configs/paper.yaml, but identification at a sample time a controller can use,
# realistic noise and damping, and every controller checked on the FD beam it was identified from.
name: recommended
seed: 1                          # one seed drives the output noise, GA and PSO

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
                                 # 13.3, 34.8 and 63.5 Hz (flexid.beam, this config)
  time_step: 2.0e-5              # s: λ² ≈ 0.0022, far inside the explicit scheme's 0.25 limit, and
                                 # a small time-discretisation error (ωΔt ≈ 0.008 at the third mode)
  duration: 3.0                  # s: the 0.65 s manoeuvre plus 2.35 s of free vibration, 750 samples at 4 ms
                                 # (375 per half: order 16's 32 parameters need 330, 10 per parameter)
  torque:                        # the bang-bang manoeuvre of configs/paper.yaml
    kind: bang_bang
    amplitude: 0.3               # N m
    start: 0.1                   # s of rest, so the data start at equilibrium
    width: 0.275                 # s per half. The pulse spectrum ∝ sin²(πfT)/f has zeros at f = k/T; 0.3 s
                                 # put one at 13.33 Hz, on mode 1 (13.25 Hz). At 0.275 s f·T = 3.64, 9.58,
                                 # 17.46 for modes 1-3, all far from integers: post-pulse tip amplitudes
                                 # 8.4, 1.5, 0.26 mm (0.22, 1.5, 0.075 mm at 0.3 s; flexid.beam, 1 % damping)
  output_noise_std: 0.0005       # m: 0.1 % of the 0.51 m tip swing, a good tip sensor (laser or camera),
                                 # so the RLS sees noise. Order 16's free-run fit % on validation (seed 1):
                                 # +67 noise-free, +39 at 0.2 mm, -97 here, -316 at 1 mm, -1595 at 5 mm
                                 # (seeds 2-5 here: +42, +5, +20, +70). The validation half is the beam at
                                 # rest with 1.9 mm RMS of decaying vibration, and the free-run error is
                                 # mostly a slow rigid-body drift (6.6 mm by the end); with a straight line
                                 # removed from the error it is 0.14 mm RMS, a fit of 92 %

identify:
  input: torque                  # u: hub torque
  output: tip_displacement       # y: tip position
  decimate: 200                  # 20 µs x 200 = 4 ms: Nyquist 125 Hz is 2x the third mode (63.5 Hz), and
                                 # 4 ms is a realistic controller rate. At 1 ms and 2 ms (decimate 50, 100)
                                 # no order up to 16 places a pole within 10 % of 13.25 or 34.8 Hz (the
                                 # nearest: 29.8-30.3 Hz, ζ ≥ 0.13); at 20 µs the poles crowd at z = 1
  normalize: true                # u and y in [-1, 1] as the paper; scales go to model.json
  split: 0.5                     # half estimates, half validates
  orders: [2, 4, 6, 8, 10, 12, 16] # order 2 is the rigid body only; each flexible mode needs 2 more, and
                                 # the truncated higher modes and the noise need spare poles: order 10
                                 # finds 13.6, 35.5, 65.5 Hz with ζ 0.19, 0.05, 0.03 (FD: 0.01), order 12
                                 # 13.26, 34.85, 63.61 Hz, order 16 13.25, 34.82, 63.52 Hz, ζ 0.010-0.014
  forgetting_factor: 1.0         # a time-invariant plant: no forgetting
  initial_covariance: 1.0e+6     # P(0) = 1e6 I, the textbook choice; at 4 ms it moves the coefficients by
                                 # 0.02-15 % from plain least squares (sweep[].batch_ls_relative_difference),
                                 # but P(0) = 1e8-1e12 selects the same order 16 with the same 13.25/34.82 Hz modes
  select: mse_simulation         # rank orders by the free-run (simulation) MSE on the validation half:
                                 # the controller is tuned on the model's simulated response, not on
                                 # one-step predictions (the one-step MSE also picks 16 here)

tune:
  # The engineering path for control (DESIGN.md: a constrained 2-DOF controller checked on FD
  # beams that differ from the nominal one). docs/tuning.md gives the measured figures.
  model_order: best              # the order picked by identify
  controller: pid2dof            # set-point weight b on P, derivative on the measurement: no kick
                                 # on the step, and integral action is kept for load rejection
  filter_coefficient: 5.0        # N, 1/s: derivative filter corner 0.8 Hz, far below the first mode
                                 # (13.3 Hz). Ms peaks at that mode on the ζ = 0.002 beams, reached
                                 # through the derivative path: with N = 10 no candidate met Ms ≤ 2
                                 # there (docs/tuning.md). N·Ts = 0.02 < 2
  bounds:                        # normalised units (u_scale 0.338 N m, y_scale 0.512 m); wide enough
    kp: [0, 4]                   # that no gain of the constrained optimum sits on an edge
    ki: [0, 4]
    kd: [0, 1]
    b: [0, 2]
  horizon: 8.0                   # s: well past the 3 s settling target, so a loop that has barely
                                 # moved is not counted as settled (settling is measured around the
                                 # steady-state value r, never around the last sample)
  reference: 1.0                 # unit step in normalised output units
  cost: itae                     # ITAE of the step error …
  load_disturbance: {amplitude: 0.1, weight: 1.0}   # … + IAE of the tip after a 0.034 N m step load
  constraints:                   # on every tuning plant
    overshoot_percent: 5.0
    settling_time: 5.0           # s, 2 % band (settling_band). The 3 s target is out of reach with
                                 # the rest: a DE search at 3 s ends 3 % short (Ms 2.06 on ζ = 0.002,
                                 # settling 3.0 s; docs/tuning.md), so the limit is the closest
                                 # feasible value found, and the cost makes settling as short as it can
    peak_torque: 1.0             # N m, physical hub torque of the step response
    sensitivity_peak: 2.0        # Ms = max |1/(1 + C_fb G)|
  settling_band: 0.02
  plants: [model, fd]            # the identified model and the FD beams below (ZOH at 4 ms)
  variants: {damping_ratio: [0.002, 0.01], payload_mass: [0.0, 0.02]}   # 4 FD beams (product)
  on_bound: error                # a gain on the box's edge means the box, not the spec, chose it
  optimizers: [ga, pso, de]
  ga: {population: 30, generations: 40, crossover_rate: 0.8, mutation_rate: 0.2, elite: 1}
  pso: {particles: 30, iterations: 40, c1: 2.0, c2: 2.0, inertia: [0.9, 0.4]}
  de: {population: 30, generations: 40}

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
  variants: {damping_ratio: [0.002, 0.01], payload_mass: [0.0, 0.02]}   # robustness table: the tuning variants
