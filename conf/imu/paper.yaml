# The paper's Table 1: laser gyro + quartz accelerometer. Its values are ImuGrade's
# defaults (drinsgen/model/imu.py): residual bias and bias stability 0.003 deg/h and 20 µg,
# 1 h correlation, ARW 0.0005 deg/sqrt(h), 10 µg/sqrt(Hz); imu.noise=false keeps only the
# deterministic errors.
