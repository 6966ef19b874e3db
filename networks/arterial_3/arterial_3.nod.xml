<?xml version="1.0" encoding="UTF-8"?>
<!-- An arterial of three signals 300 m apart (west-east), each crossed by a north-south street. -->
<nodes>
    <node id="W" x="-500" y="0" type="dead_end"/>
    <node id="E" x="1100" y="0" type="dead_end"/>
    <node id="J1" x="0" y="0" type="traffic_light" tl="J1"/>
    <node id="N1" x="0" y="400" type="dead_end"/>
    <node id="S1" x="0" y="-400" type="dead_end"/>
    <node id="J2" x="300" y="0" type="traffic_light" tl="J2"/>
    <node id="N2" x="300" y="400" type="dead_end"/>
    <node id="S2" x="300" y="-400" type="dead_end"/>
    <node id="J3" x="600" y="0" type="traffic_light" tl="J3"/>
    <node id="N3" x="600" y="400" type="dead_end"/>
    <node id="S3" x="600" y="-400" type="dead_end"/>
</nodes>
