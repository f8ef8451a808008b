<?xml version="1.0" encoding="UTF-8"?>
<!-- A straight three-lane motorway, 3.5 km, west to east. -->
<nodes>
    <node id="west" x="0.0" y="0.0" type="priority"/>
    <node id="east" x="3500.0" y="0.0" type="priority"/>
</nodes>
