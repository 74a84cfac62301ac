"""Physical constants and site defaults: the one place each value lives.

References
----------
.. [1] Kopp, G. and Lean, J. L. (2011), "A new, lower value of total solar
   irradiance: Evidence and climate significance", Geophys. Res. Lett. 38,
   L01706. https://doi.org/10.1029/2010GL045777
.. [2] IAU 2015 Resolution B3 on nominal solar and planetary conversion
   constants. https://doi.org/10.48550/arXiv.1510.07674
"""

from __future__ import annotations

import math

#: Astronomical unit [m] (IAU 2012 B2, exact).
AU_M: float = 149_597_870_700.0

#: Nominal solar radius [m] (IAU 2015 B3).
SUN_RADIUS_M: float = 695_700_000.0

#: Total solar irradiance at 1 au [W m-2] [1].
SOLAR_CONSTANT_W_M2: float = 1361.0

#: Mean lunar radius [m] (IAU/IAG, as used by lunarsky's MoonLocation).
MOON_RADIUS_M: float = 1_737_100.0

#: LuSEE-Night landing site, lunar latitude [deg] (paper, sec. 3).
SITE_LAT_DEG: float = -23.815

#: LuSEE-Night landing site, lunar east longitude [deg] (paper, sec. 3).
SITE_LON_DEG: float = 182.25

#: Site height above the mean lunar sphere [m].
SITE_HEIGHT_M: float = 0.0

#: Angular radius of the solar disk seen from 1 au [deg]: ``asin(R_sun / 1 au)``
#: (0.26656 deg); at distance ``r`` it is ``asin(R_sun / r)``.
SUN_ANGULAR_RADIUS_1AU_DEG: float = math.degrees(math.asin(SUN_RADIUS_M / AU_M))
