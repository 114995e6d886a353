"""granflow reader plugin ``mercurydpm``: MercuryDPM ``.data`` files."""

from granflow_reader_mercury.reader import MercuryDataConfig, MercuryDataReader

__all__ = ["MercuryDataConfig", "MercuryDataReader"]
