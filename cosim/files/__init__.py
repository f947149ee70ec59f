"""The files users write and read: system files (TOML), study files, the excitation of an
[identification] table, SSP packages (read and written), and the bundled examples with
their one resolver."""
