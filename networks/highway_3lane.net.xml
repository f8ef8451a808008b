<?xml version="1.0" encoding="UTF-8"?>

<!-- generated on 2026-12-13T06:38:18.472017+00:00 by Eclipse SUMO netconvert 1.28.0
<netconvertConfiguration xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/netconvertConfiguration.xsd">

    <input>
        <node-files value="/work/main/networks/highway_3lane.nod.xml"/>
        <edge-files value="/work/main/networks/highway_3lane.edg.xml"/>
    </input>

    <output>
        <output-file value="/work/main/networks/highway_3lane.net.xml"/>
    </output>

    <junctions>
        <no-turnarounds value="true"/>
    </junctions>

</netconvertConfiguration>
-->

<net version="1.20" junctionCornerDetail="5" limitTurnSpeed="5.50" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.00,0.00" convBoundary="0.00,0.00,3500.00,0.00" origBoundary="0.00,0.00,3500.00,0.00" projParameter="!"/>

    <edge id="main" from="west" to="east" priority="1">
        <lane id="main_0" index="0" speed="36.11" length="3500.00" width="3.20" shape="0.00,-8.00 3500.00,-8.00"/>
        <lane id="main_1" index="1" speed="36.11" length="3500.00" width="3.20" shape="0.00,-4.80 3500.00,-4.80"/>
        <lane id="main_2" index="2" speed="36.11" length="3500.00" width="3.20" shape="0.00,-1.60 3500.00,-1.60"/>
    </edge>

    <junction id="east" type="dead_end" x="3500.00" y="0.00" incLanes="main_0 main_1 main_2" intLanes="" shape="3500.00,-9.60 3500.00,0.00"/>
    <junction id="west" type="dead_end" x="0.00" y="0.00" incLanes="" intLanes="" shape="0.00,0.00 0.00,-9.60"/>

</net>
