<?xml version="1.0" encoding="UTF-8"?>
<!-- A variable speed sign over the motorway's three lanes: 120 km/h, then 100 km/h from 60 s
     (the ego, at 30 m/s before, slows to it). -->
<additional>
    <variableSpeedSign id="limit" lanes="main_0 main_1 main_2">
        <step time="0" speed="33.33"/>
        <step time="60" speed="27.78"/>
    </variableSpeedSign>
</additional>
