"""The IPBSMC FMU: its pythonfmu slave class (``ipbsmc_slave``)."""
