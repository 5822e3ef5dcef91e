"""Parameter studies and tuning over the FMUs: study files (shipped beside this
module), plans, workers, the local and Dask engines, results, plots, the tuner."""
