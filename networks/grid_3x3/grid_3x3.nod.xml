<?xml version="1.0" encoding="UTF-8"?>
<!-- A 3 x 3 grid of signals 300 m apart: columns A-C west to east, rows 1-3 north to south.
     Approaches into the grid start 500 m out; exits end 200 m out. -->
<nodes>
    <node id="A1" x="0" y="0" type="traffic_light" tl="A1"/>
    <node id="B1" x="300" y="0" type="traffic_light" tl="B1"/>
    <node id="C1" x="600" y="0" type="traffic_light" tl="C1"/>
    <node id="A2" x="0" y="-300" type="traffic_light" tl="A2"/>
    <node id="B2" x="300" y="-300" type="traffic_light" tl="B2"/>
    <node id="C2" x="600" y="-300" type="traffic_light" tl="C2"/>
    <node id="A3" x="0" y="-600" type="traffic_light" tl="A3"/>
    <node id="B3" x="300" y="-600" type="traffic_light" tl="B3"/>
    <node id="C3" x="600" y="-600" type="traffic_light" tl="C3"/>
    <node id="W1" x="-500" y="-3.2" type="dead_end"/>
    <node id="W1_out" x="-200" y="3.2" type="dead_end"/>
    <node id="E1" x="1100" y="3.2" type="dead_end"/>
    <node id="E1_out" x="800" y="-3.2" type="dead_end"/>
    <node id="W2" x="-500" y="-303.2" type="dead_end"/>
    <node id="W2_out" x="-200" y="-296.8" type="dead_end"/>
    <node id="E2" x="1100" y="-296.8" type="dead_end"/>
    <node id="E2_out" x="800" y="-303.2" type="dead_end"/>
    <node id="W3" x="-500" y="-603.2" type="dead_end"/>
    <node id="W3_out" x="-200" y="-596.8" type="dead_end"/>
    <node id="E3" x="1100" y="-596.8" type="dead_end"/>
    <node id="E3_out" x="800" y="-603.2" type="dead_end"/>
    <node id="NA" x="-3.2" y="500" type="dead_end"/>
    <node id="NA_out" x="3.2" y="200" type="dead_end"/>
    <node id="SA" x="3.2" y="-1100" type="dead_end"/>
    <node id="SA_out" x="-3.2" y="-800" type="dead_end"/>
    <node id="NB" x="296.8" y="500" type="dead_end"/>
    <node id="NB_out" x="303.2" y="200" type="dead_end"/>
    <node id="SB" x="303.2" y="-1100" type="dead_end"/>
    <node id="SB_out" x="296.8" y="-800" type="dead_end"/>
    <node id="NC" x="596.8" y="500" type="dead_end"/>
    <node id="NC_out" x="603.2" y="200" type="dead_end"/>
    <node id="SC" x="603.2" y="-1100" type="dead_end"/>
    <node id="SC_out" x="596.8" y="-800" type="dead_end"/>
</nodes>
