"""Where the committed test inputs are: every test reads bytes inside the repository.

``fixtures/mocap`` holds 11 Bandai Namco Research clips (CC BY-NC 4.0), ``fixtures/wiimote`` the
xwiimote EEPROM and descriptor dumps (MIT); each folder's README gives source and licence.
"""

from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FIXTURES = ROOT / "fixtures"
MOCAP = FIXTURES / "mocap"
WIIMOTE = FIXTURES / "wiimote"
