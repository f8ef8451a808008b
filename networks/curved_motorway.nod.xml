<?xml version="1.0" encoding="UTF-8"?>
<!-- A curved three-lane motorway, about 4.9 km: arcs both ways, an S-bend, an OpenStreetMap-like
     polyline with kinks, an exit. Node positions are on the road's left edge (the edges' shapes). -->
<nodes>
    <node id="west" x="0.00" y="0.00" type="priority"/>
    <node id="n1" x="1000.00" y="0.00" type="priority"/>
    <node id="n2" x="1385.67" y="140.37" type="priority"/>
    <node id="n3" x="1674.93" y="245.65" type="priority"/>
    <node id="n4" x="1933.04" y="164.27" type="priority"/>
    <node id="n5" x="2440.15" y="-155.90" type="priority"/>
    <node id="diverge" x="2656.65" y="-280.90" type="priority"/>
    <node id="n6" x="3022.68" y="-646.92" type="priority"/>
    <node id="n7" x="3369.09" y="-846.92" type="priority"/>
    <node id="east" x="4169.09" y="-846.92" type="priority"/>
    <node id="ramp_end" x="2819.28" y="-482.42" type="priority"/>
</nodes>
