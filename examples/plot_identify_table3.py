"""
Fit the valve and the spring to the paper's Table 3
===================================================

:func:`identification.identify` refits named parameters of the model to a steady-state
table: each row is simulated from rest with its own initial pressures, exhausted for its
``t_open_s`` and settled; the derivatives of every final value with respect to the free
parameters are exact (CasADi, through the integrator and the settling rootfinder). Here
the effective valve conductance ``C`` and the mounting spring ``K_S`` are fitted to the odd
rows of the built-in Table 3 (the plant's measurements) and the even rows are held out.
"""
import matplotlib.pyplot as plt
import numpy as np

from identification import FitSettings, IdentifySettings, identify
from pam_casadi import ActuatorModel
from pam_casadi.data import load_steady_table
from pam_casadi.paths import data_file
from pam_casadi.steady import predict_steady_rows

model = ActuatorModel()
table = load_steady_table(data_file("table3_measured.csv"))
held = list(range(1, len(table["t_open_s"]), 2))          # rows 2, 4, ... (0-based 1, 3, ...)
result = identify(model, steady=table, free=["C_m3_per_s_pa", "K_S_N"], holdout_rows=held,
                  settings=IdentifySettings(fit=FitSettings(n_starts=1), force_poly="none"))

frame = result.to_frame()          # a pandas DataFrame, one row per parameter
print(frame[["parameter", "value", "std_error", "ci95_low", "ci95_high"]].to_string(index=False))
print("held-out RMSE:", {k: round(v, 3) for k, v in result.holdout_rmse("steady").items()})

# %%
# The fitted set against the calibrated one, row by row (circles: fitted rows, squares:
# held-out rows).
before, _ = predict_steady_rows(table, model.params)
after, _ = predict_steady_rows(table, result.params)
t = table["t_open_s"]
fit_rows = np.setdiff1d(np.arange(len(t)), held)
fig, ax = plt.subplots(figsize=(7, 4))
ax.plot(t, table["theta_final_deg"], "k-", lw=1, label="plant (Table 3)")
ax.plot(t, before["theta_final_deg"], "--", label="calibrated set")
ax.plot(t[fit_rows], after["theta_final_deg"][fit_rows], "o", label="refitted, fitted rows")
ax.plot(t[held], after["theta_final_deg"][held], "s", label="refitted, held-out rows")
ax.set_xlabel("exhaust opening T0 [s]")
ax.set_ylabel("final arm angle [deg]")
ax.legend()
fig.tight_layout()
