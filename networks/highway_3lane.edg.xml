<?xml version="1.0" encoding="UTF-8"?>
<!-- Three lanes of 3.2 m; 36.11 m/s = 130 km/h. -->
<edges>
    <edge id="main" from="west" to="east" numLanes="3" width="3.2" speed="36.11" priority="1"/>
</edges>
