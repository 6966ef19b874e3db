<?xml version="1.0" encoding="UTF-8"?>
<!-- The training network of the 3 x 3 grid: the same signals, lanes and detectors, with the
     approaches into the grid starting 180 m out instead of 500 m and the exits ending 100 m out
     instead of 200 m (beyond every detector); the links between signals are unchanged. -->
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
    <node id="W1" x="-180" y="-3.2" type="dead_end"/>
    <node id="W1_out" x="-100" y="3.2" type="dead_end"/>
    <node id="E1" x="780" y="3.2" type="dead_end"/>
    <node id="E1_out" x="700" y="-3.2" type="dead_end"/>
    <node id="W2" x="-180" y="-303.2" type="dead_end"/>
    <node id="W2_out" x="-100" y="-296.8" type="dead_end"/>
    <node id="E2" x="780" y="-296.8" type="dead_end"/>
    <node id="E2_out" x="700" y="-303.2" type="dead_end"/>
    <node id="W3" x="-180" y="-603.2" type="dead_end"/>
    <node id="W3_out" x="-100" y="-596.8" type="dead_end"/>
    <node id="E3" x="780" y="-596.8" type="dead_end"/>
    <node id="E3_out" x="700" y="-603.2" type="dead_end"/>
    <node id="NA" x="-3.2" y="180" type="dead_end"/>
    <node id="NA_out" x="3.2" y="100" type="dead_end"/>
    <node id="SA" x="3.2" y="-780" type="dead_end"/>
    <node id="SA_out" x="-3.2" y="-700" type="dead_end"/>
    <node id="NB" x="296.8" y="180" type="dead_end"/>
    <node id="NB_out" x="303.2" y="100" type="dead_end"/>
    <node id="SB" x="303.2" y="-780" type="dead_end"/>
    <node id="SB_out" x="296.8" y="-700" type="dead_end"/>
    <node id="NC" x="596.8" y="180" type="dead_end"/>
    <node id="NC_out" x="603.2" y="100" type="dead_end"/>
    <node id="SC" x="603.2" y="-780" type="dead_end"/>
    <node id="SC_out" x="596.8" y="-700" type="dead_end"/>
</nodes>
