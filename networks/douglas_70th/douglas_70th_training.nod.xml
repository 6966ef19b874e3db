<?xml version="1.0" encoding="UTF-8"?>
<!-- The training network of Douglas Ave & 70th St: the same signal, lanes and detectors, with the
     approaches starting 180 m out instead of 750 m and the exits ending 100 m out instead of 250 m.
     Every detector lies within 137.9 m upstream of the stop bar or 1 m into an exit, so the agent
     sees the same readings while SUMO simulates far fewer vehicles under the heavy training demand. -->
<nodes>
    <node id="C" x="0" y="0" type="traffic_light" tl="C"/>
    <node id="N" x="-3.2" y="180" type="dead_end"/>
    <node id="S" x="3.2" y="-180" type="dead_end"/>
    <node id="W" x="-180" y="-3.2" type="dead_end"/>
    <node id="E" x="180" y="3.2" type="dead_end"/>
    <node id="N_out" x="3.2" y="100" type="dead_end"/>
    <node id="S_out" x="-3.2" y="-100" type="dead_end"/>
    <node id="W_out" x="-100" y="3.2" type="dead_end"/>
    <node id="E_out" x="100" y="-3.2" type="dead_end"/>
</nodes>
