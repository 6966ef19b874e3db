<?xml version="1.0" encoding="UTF-8"?>
<!-- An arterial of three signals 300 m apart (west-east), each crossed by a north-south street.
     Approaches into the corridor start 500 m (main line) or 400 m (cross streets) out; exits end 200 m out. -->
<nodes>
    <node id="W" x="-500" y="-3.2" type="dead_end"/>
    <node id="E" x="1100" y="3.2" type="dead_end"/>
    <node id="W_out" x="-200" y="3.2" type="dead_end"/>
    <node id="E_out" x="800" y="-3.2" type="dead_end"/>
    <node id="J1" x="0" y="0" type="traffic_light" tl="J1"/>
    <node id="N1" x="-3.2" y="400" type="dead_end"/>
    <node id="S1" x="3.2" y="-400" type="dead_end"/>
    <node id="N1_out" x="3.2" y="200" type="dead_end"/>
    <node id="S1_out" x="-3.2" y="-200" type="dead_end"/>
    <node id="J2" x="300" y="0" type="traffic_light" tl="J2"/>
    <node id="N2" x="296.8" y="400" type="dead_end"/>
    <node id="S2" x="303.2" y="-400" type="dead_end"/>
    <node id="N2_out" x="303.2" y="200" type="dead_end"/>
    <node id="S2_out" x="296.8" y="-200" type="dead_end"/>
    <node id="J3" x="600" y="0" type="traffic_light" tl="J3"/>
    <node id="N3" x="596.8" y="400" type="dead_end"/>
    <node id="S3" x="603.2" y="-400" type="dead_end"/>
    <node id="N3_out" x="603.2" y="200" type="dead_end"/>
    <node id="S3_out" x="596.8" y="-200" type="dead_end"/>
</nodes>
