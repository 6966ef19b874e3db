<?xml version="1.0" encoding="UTF-8"?>
<!-- Douglas Ave & 70th St with turning movements: one signalised 4-way node. Each approach starts
     750 m out (N, S, W, E) with two lanes; 75 m before the stop bar (Nb, ...) a left-turn bay opens
     on its inner side. Exits end 250 m out (N_out, ...). -->
<nodes>
    <node id="C" x="0" y="0" type="traffic_light" tl="C"/>
    <node id="N" x="-4.8" y="750" type="dead_end"/>
    <node id="S" x="4.8" y="-750" type="dead_end"/>
    <node id="W" x="-750" y="-4.8" type="dead_end"/>
    <node id="E" x="750" y="4.8" type="dead_end"/>
    <node id="Nb" x="-4.8" y="75" type="priority"/>
    <node id="Sb" x="4.8" y="-75" type="priority"/>
    <node id="Wb" x="-75" y="-4.8" type="priority"/>
    <node id="Eb" x="75" y="4.8" type="priority"/>
    <node id="N_out" x="3.2" y="250" type="dead_end"/>
    <node id="S_out" x="-3.2" y="-250" type="dead_end"/>
    <node id="W_out" x="-250" y="3.2" type="dead_end"/>
    <node id="E_out" x="250" y="-3.2" type="dead_end"/>
</nodes>
