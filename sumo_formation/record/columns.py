"""The record's tables: the columns of vehicles.csv and events.csv, and the bytes a row of
each holds in memory, beside the columns they count.

The memory estimate of a scenario (:func:`sumo_formation.scenario.memory_needs`) sizes a
run's record from these at load time; this module imports nothing, so the scenario layer
reads it without importing the record's own modules (NumPy, the compiled formatters).
"""

from __future__ import annotations

#: vehicles.csv: one row per vehicle and recorded sample.
VEHICLE_COLUMNS = ("time_s", "vehicle", "x_m", "y_m", "vx_mps", "vy_mps", "ref_x_m", "ref_y_m",
                   "err_x_m", "err_y_m", "w_x_mps2", "w_y_mps2", "u_x_mps2", "u_y_mps2",
                   "a_x_mps2", "a_y_mps2")
#: events.csv: one row per trigger of an axis of a vehicle.
EVENT_COLUMNS = ("time_s", "vehicle", "axis", "value")

#: A row of vehicles.csv in memory [bytes]: its columns as 8-byte values (the frame it is
#: written from). The in-memory record's arrays hold about as much per vehicle sample
#: (x, v, ref, err, w, u, a: 7 x 2 float64, with the times), so a record in memory needs
#: twice this per row while vehicles.csv is written.
ROW_BYTES = 8 * len(VEHICLE_COLUMNS)
#: An event held in memory, about [bytes]: its step, vehicle, axis and value, and its row
#: of events.csv's frame while the file is written.
EVENT_BYTES = 100
#: Rows of vehicles.csv a streamed record holds before it writes them [rows].
FLUSH_ROWS = 50_000
#: A row a streamed record holds, about [bytes]: its values, their rounded and stacked
#: copies and its formatted line.
STREAM_ROW_BYTES = 1024
