"""The paper's published figures (Wu et al., SMIRL), printed beside ours in the tables. Not ours: theirs."""

NID_TABLE = {  # Table I: feature deviation (mean, std), MED (mean, std), wins of 33, log-likelihood
    "SMIRL": {"a_lon": (0.16, 0.12), "j_lon": (0.20, 0.15), "v_des": (0.09, 0.04), "a_lat": (0.09, 0.03),
              "med": (0.21, 0.06), "wins": 33, "log_likelihood": -238.98},
    "Opt-IRL": {"a_lon": (0.19, 0.19), "j_lon": (0.32, 0.19), "v_des": (0.13, 0.06), "a_lat": (0.11, 0.03),
                "med": (0.29, 0.09), "wins": 0, "log_likelihood": -398.93},
    "CIOC": {"a_lon": (0.48, 0.42), "j_lon": (0.23, 0.17), "v_des": (0.10, 0.07), "a_lat": (0.06, 0.05),
             "med": (0.23, 0.09), "wins": 0, "log_likelihood": -662.16},
    "GCL": {"med": (3.73, 1.95), "wins": 0, "log_likelihood": -1377.65},
}
ID_TABLE = {  # Table II, wins of 83
    "SMIRL": {"a_lon": (0.15, 0.24), "j_lon": (0.54, 0.19), "a_lat": (0.19, 0.24), "v_des": (0.034, 0.026),
              "fut_dist": (0.012, 0.0078), "fut_int_dist": (0.032, 0.045), "med": (0.066, 0.038), "wins": 63,
              "log_likelihood": -515.97},
    "Opt-IRL": {"a_lon": (0.69, 1.04), "j_lon": (0.55, 0.40), "a_lat": (0.20, 0.23), "v_des": (0.083, 0.11),
                "fut_dist": (0.021, 0.018), "fut_int_dist": (0.043, 0.066), "med": (0.14, 0.16), "wins": 4,
                "log_likelihood": -802.01},
    "CIOC": {"a_lon": (0.42, 0.77), "j_lon": (0.69, 0.26), "a_lat": (0.26, 0.23), "v_des": (0.064, 0.10),
             "fut_dist": (0.023, 0.012), "fut_int_dist": (0.045, 0.10), "med": (0.14, 0.14), "wins": 9,
             "log_likelihood": -595.27},
    "GCL": {"med": (1.53, 1.16), "wins": 0, "log_likelihood": -1196.75},
}
WEIGHTS = {  # Table III, normalised so that a_lon = 1
    "NID": {"a_lon": 1, "j_lon": 0.363, "a_lat": 0.001, "v_des": 0.14},
    "ID": {"a_lon": 1, "j_lon": 0.007, "a_lat": 0.002, "v_des": 0.102, "fut_dist": 0.007, "fut_int_dist": 0.022},
}
GENERALIZATION = {  # Tables IV (MED, m) and V (log-likelihood): seen / unseen
    "SMIRL": {"NID": (0.21, 0.74, -238.98, -399.85), "ID": (0.066, 0.072, -515.97, -571.60)},
    "Opt-IRL": {"NID": (0.29, 0.89, -398.93, -472.51), "ID": (0.14, 0.17, -802.01, -870.72)},
    "CIOC": {"NID": (0.23, 0.90, -662.16, -1153.74), "ID": (0.14, 0.16, -595.27, -621.13)},
    "GCL": {"NID": (3.73, 46.70, -1377.65, -3140.24), "ID": (1.53, 4.69, -1196.75, -2898.64)},
}
REDISTRIBUTION = {  # Tables VI and VII: SMIRL with / without re-distribution (MED, wins, log-likelihood)
    "NID": {"with": (0.21, 33, -238.982), "without": (0.26, 0, -259.064)},
    "ID": {"with": (0.072, 76, -515.965), "without": (0.067, 0, -557.307)},
}
MINUTES = {"NID": {"SMIRL": 6, "CIOC": 60, "Opt-IRL": 1800, "GCL": 40},
           "ID": {"SMIRL": 5, "CIOC": 90, "Opt-IRL": 1260, "GCL": 30}}
