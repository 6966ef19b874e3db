<?xml version="1.0" encoding="UTF-8"?>
<!-- The training network of Douglas Ave & 70th St: the same signal, lanes and detectors, with the
     approaches starting 250 m out instead of 750 m. Every detector lies within 137.9 m of the stop
     bar, so the agent sees the same readings while SUMO simulates far fewer queued vehicles under
     the heavy training demand. Exits end 250 m out, as in the full network. -->
<nodes>
    <node id="C" x="0" y="0" type="traffic_light" tl="C"/>
    <node id="N" x="-3.2" y="250" type="dead_end"/>
    <node id="S" x="3.2" y="-250" type="dead_end"/>
    <node id="W" x="-250" y="-3.2" type="dead_end"/>
    <node id="E" x="250" y="3.2" type="dead_end"/>
    <node id="N_out" x="3.2" y="250" type="dead_end"/>
    <node id="S_out" x="-3.2" y="-250" type="dead_end"/>
    <node id="W_out" x="-250" y="3.2" type="dead_end"/>
    <node id="E_out" x="250" y="-3.2" type="dead_end"/>
</nodes>
