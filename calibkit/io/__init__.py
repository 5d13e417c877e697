"""Readers and writers of real instrument and robot formats; units are converted here.

Every measurement reader returns ``(raw, ms)``: the table as parsed (file units, never
modified) and a :class:`~calibkit.core.measurements.MeasurementSet` in SI units whose ``meta``
records what the reader assumed (``units``, ``conventions``, ``columns`` — internal name →
file column, ``ignored_columns``, ``non_finite`` and ``warnings``). Rows with missing or
non-finite values are kept and reported; :func:`calibkit.core.cleaning.clean` excludes them with a
reason. Bad input raises :class:`~calibkit.core.errors.DataError` naming the file, row and column.

=========================  ==============================================================
``read_measurements``      sniff the format (calibkit / IPA / FIGAROH) and read
``read_ipa``               Fraunhofer IPA UR10 laser-tracker series (``;``, decimal comma)
``read_ipa_handeye``       IPA ``calibration_handeye_*.csv`` → SI table
``read_ipa_transform``     IPA ``Trafo_TM_F_*.txt`` → (4, 4), m
``read_figaroh``           FIGAROH ``x1,y1,z1,… + joints`` CSV
``read_calibkit_csv``      calibkit's own CSV (and the virtual cell's export)
``write_calibkit_csv``     write calibkit's CSV (exact round trip)
``read_generic_csv``       any CSV, through a column mapping with declared units
=========================  ==============================================================
"""

from calibkit.io.figaroh import read_figaroh
from calibkit.io.generic import load_table, read_generic_csv
from calibkit.io.ipa import handeye_transforms, read_ipa, read_ipa_handeye, read_ipa_transform
from calibkit.io.readers import (read_calibkit_csv, read_measurements, sniff_format,
                                 write_calibkit_csv)

from calibkit.io.streams import clock_offset, pair_plateaus, static_plateaus  # noqa: E402

__all__ = ["clock_offset", "pair_plateaus", "static_plateaus", "handeye_transforms", "load_table", "read_calibkit_csv", "read_figaroh",
           "read_generic_csv", "read_ipa", "read_ipa_handeye", "read_ipa_transform",
           "read_measurements", "sniff_format", "write_calibkit_csv"]
