<?xml version="1.0" encoding="UTF-8"?>
<!-- Douglas Ave (west-east) & 70th St (north-south), Des Moines: one signalised 4-way node.
     Approaches start 750 m out (N, S, W, E); exits end 250 m out (N_out, ...). -->
<nodes>
    <node id="C" x="0" y="0" type="traffic_light" tl="C"/>
    <node id="N" x="-3.2" y="750" type="dead_end"/>
    <node id="S" x="3.2" y="-750" type="dead_end"/>
    <node id="W" x="-750" y="-3.2" type="dead_end"/>
    <node id="E" x="750" y="3.2" type="dead_end"/>
    <node id="N_out" x="3.2" y="250" type="dead_end"/>
    <node id="S_out" x="-3.2" y="-250" type="dead_end"/>
    <node id="W_out" x="-250" y="3.2" type="dead_end"/>
    <node id="E_out" x="250" y="-3.2" type="dead_end"/>
</nodes>
