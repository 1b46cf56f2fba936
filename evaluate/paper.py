"""The seed paper's reported figures (Table 2 and the headline), for side-by-side reports."""

#: mean diagnosis time (s) per sensor and class 1/2/3, and correct/total, from Table 2
TABLE2 = {
    "gyro1_x": ((1460.9, 672.0, 468.1), (30, 30)),
    "gyro1_y": ((1721.7, 631.8, 491.4), (29, 30)),
    "gyro1_z": ((1106.6, 659.5, 436.4), (30, 30)),
    "gyro2_x": ((1499.9, 750.6, 432.3), (30, 30)),
    "gyro2_y": ((1034.2, 696.9, 467.8), (30, 30)),
    "gyro2_z": ((1265.6, 451.7, 399.7), (28, 30)),
    "acc1_x": ((283.4, 240.4, 227.3), (30, 30)),
    "acc1_y": ((277.1, 239.5, 228.1), (30, 30)),
    "acc1_z": ((537.5, 272.4, 247.9), (30, 30)),
    "acc2_x": ((280.2, 242.3, 227.0), (30, 30)),
    "acc2_y": ((274.6, 239.8, 227.7), (30, 30)),
    "acc2_z": ((513.3, 281.6, 245.4), (30, 30)),
}
#: class means over the six gyros / six accelerometers
CLASS_MEANS = {"gyro": (1348.2, 643.8, 449.3), "acc": (360.0, 252.7, 233.9)}
CORRECT_RATE = 357 / 360

#: the paper's Monte Carlo design (faults: paper_mc, experiment: paper_table2)
DURATION_H = 72.0
ONSET_WINDOW_H = (24.0, 48.0)
SENSORS = tuple(TABLE2)
GYRO_CLASSES_DPH = (0.1, 0.2, 0.3)
ACC_CLASSES_UG = (1000.0, 2000.0, 3000.0)


def design_differences(config: dict) -> list[str]:
    """How a dataset's stored config (the shard's ``config`` attribute, parsed) departs from
    the paper's Table 2 design: 72 h runs, positive step faults on all 12 sensors in the
    three magnitude classes, onsets in [24 h, 48 h].  Empty: the Table 2 comparison is meaningful
    (the number of runs may differ; the report shows it)."""
    faults = config.get("faults") or {}
    out = []

    def same(a, b):
        try:
            return len(a) == len(b) and all(abs(float(x) - float(y)) < 1e-9 for x, y in zip(a, b))
        except (TypeError, ValueError):
            return False

    if not same([config.get("duration_h")], [DURATION_H]):
        out.append(f"duration {config.get('duration_h')} h, not {DURATION_H:g} h")
    if faults.get("mode") != "paper_mc":
        out.append(f"fault mode {faults.get('mode')!r}, not 'paper_mc' (12 sensors × 3 classes)")
    else:
        if list(faults.get("sensors") or []) != list(SENSORS):
            out.append(f"faulty sensors {faults.get('sensors')}, not all 12")
        if not same(faults.get("gyro_classes_dph") or [], GYRO_CLASSES_DPH):
            out.append(f"gyro classes {faults.get('gyro_classes_dph')} °/h, not {list(GYRO_CLASSES_DPH)}")
        if not same(faults.get("acc_classes_ug") or [], ACC_CLASSES_UG):
            out.append(f"accelerometer classes {faults.get('acc_classes_ug')} µg, not {list(ACC_CLASSES_UG)}")
        if not same(faults.get("onset_window_h") or [], ONSET_WINDOW_H):
            out.append(f"onset window {faults.get('onset_window_h')} h, not {list(ONSET_WINDOW_H)}")
        if faults.get("kind", "step") != "step":
            out.append(f"fault kind {faults.get('kind')!r}, not 'step'")
        if faults.get("sign", "positive") != "positive":
            out.append(f"fault sign {faults.get('sign')!r}, not 'positive'")
    # the method as the paper ran it: the normalised STF and its Bayes test at threshold 100
    variant = (config.get("filter") or {}).get("variant", "rnstf")
    if variant != "rnstf":
        out.append(f"filter {variant!r}, not the paper's 'rnstf'")
    threshold = (config.get("diagnosis") or {}).get("threshold", 100.0)
    if not same([threshold] if not isinstance(threshold, (list, tuple)) else threshold,
                [100.0] * (len(threshold) if isinstance(threshold, (list, tuple)) else 1)):
        out.append(f"diagnosis threshold {threshold}, not the paper's 100")
    return out


__all__ = ["TABLE2", "CLASS_MEANS", "CORRECT_RATE", "DURATION_H", "ONSET_WINDOW_H", "SENSORS",
           "GYRO_CLASSES_DPH", "ACC_CLASSES_UG", "design_differences"]
