# `drinsgen --help` (selected in config.yaml). Keep in step with README.md's tables.
app_name: drinsgen
header: |
  drinsgen: labelled fault datasets for redundant dual-axis rotational INS (one job = one shard).

  Usage: drinsgen [KEY=VALUE ...]      one shard, e.g. datasets/default/shard-00000.h5
         drinsgen -m KEY=A,B ...       a sweep (hydra/launcher=joblib for parallel jobs)
         drinsgen --cfg job --resolve  print the resolved configuration and stop
         drinseval dataset=PATH        score a dataset (drinseval --help)
         drinsgen benchmark=paper|sweep|realistic split=train|val|test size=mini|full|large
                                       a named benchmark split; drinsgen-verify DIR checks a copy
footer: |
  Bad values stop before any work with one line naming the field (HYDRA_FULL_ERROR=1: traceback).
  Hydra's own flags: drinsgen --hydra-help
template: |
  ${hydra.help.header}
  == Experiments (experiment=NAME) ==
    experiment=paper_table2   the paper's Monte Carlo: 12 sensors x 3 classes x 10 runs, 72 h each
    experiment=paper_fig5     the six single faults of Fig. 5 at 24 h, stored every 5 s
    experiment=fault_free     100 fault-free 72 h runs, for the false-alarm rate
    experiment=observability  Fig. 1: observability degree of system 1's biases, VP vs AVP
    experiment=quick          a one-minute smoke dataset
    experiment=realistic      every unmodelled error source on, a sweep of fault kinds and magnitudes, 72 h

  == Overrides users need most ==
    n_trajectories=N duration_h=H seed=S shard=K output_dir=DIR   size, length (h), randomness, shard, where
    device=cpu|cuda dtype=float64|float32 batch_size=N threads=N  where and how fast (batch_size never changes the data)
    backend=auto|compiled|torch  the compiled CPU kernels or the eager PyTorch references (auto: compiled on the CPU)
    fidelity=error_state|strapdown sim.imu_rate_hz=HZ             linear error model, or two strapdown mechanisations
    rotation=sixteen|single_axis|none rotation.offset_s=S         the scheme and system 2's start offset
    trajectory=moored|cruise trajectory.latitude_deg=D trajectory.speed_mps=V
    imu=paper|marine_fog imu.noise=false                          IMU grade; noise=false: deterministic errors only
    faults=none | faults=paper_mc faults.fault_fraction=0.5 duration_h=72   no faults; the paper's design (onsets 24-48 h) with half the runs fault-free
    faults=single faults.sensor=acc1_y faults.onset_s=S faults.magnitude=M   one fault in every run (deg/h or ug); faults.kind=ramp faults.ramp_s=S
    faults=sweep faults.kinds=[step,noise] faults.gyro_range_dph=[LO,HI]   random kind, log-uniform magnitude, random sign
    realism=marine realism.sources=[flexure,gimbal]               error sources the filter does not model (truth only)
    filter=rnstf|stf|kf filter.weakening=B filter.forgetting=RHO  the filter variant and its parameters
    filter.form=auto|covariance|square_root                       P itself or its square-root factor (auto: square root in float32)
    diagnosis.threshold=T diagnosis.window_s=S diagnosis.confirm_s=S   the test
    store.every_s=S store.truth=true                              decimation of the stored series; also the true error states
    store.z_every_s=S store.reduce=sample|mean                    the observations' interval; samples or interval means
    store.compression=gzip|none store.compression_level=1|2|3     HDF5's filters: the bytes, not the data (same config hash)
    detectors=[kf_bayes,stf_bayes,chi2,cusum] detection.chi2.window_s=S   more detectors in the same pass (/detectors/<name>)
    detectors=[glr] detection.glr.window_s=S detection.glr.onset_step_s=S   the GLR bias-step test (Willsky & Jones) on the KF's innovations

  == Configuration groups (group=option) ==
  $APP_CONFIG_GROUPS

  ${hydra.help.footer}
