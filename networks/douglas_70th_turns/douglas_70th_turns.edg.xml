<?xml version="1.0" encoding="UTF-8"?>
<!-- 56 km/h (15.65 m/s) everywhere. Each approach: two through lanes (the curb one shared with the
     right turn) for 675 m, then a 75 m stretch of three lanes, the third a left-turn bay. Exits have
     two lanes. -->
<edges>
    <edge id="N2Nb" from="N" to="Nb" numLanes="2" speed="15.65"/>
    <edge id="S2Sb" from="S" to="Sb" numLanes="2" speed="15.65"/>
    <edge id="W2Wb" from="W" to="Wb" numLanes="2" speed="15.65"/>
    <edge id="E2Eb" from="E" to="Eb" numLanes="2" speed="15.65"/>
    <edge id="N2C" from="Nb" to="C" numLanes="3" speed="15.65"/>
    <edge id="S2C" from="Sb" to="C" numLanes="3" speed="15.65"/>
    <edge id="W2C" from="Wb" to="C" numLanes="3" speed="15.65"/>
    <edge id="E2C" from="Eb" to="C" numLanes="3" speed="15.65"/>
    <edge id="C2N" from="C" to="N_out" numLanes="2" speed="15.65"/>
    <edge id="C2S" from="C" to="S_out" numLanes="2" speed="15.65"/>
    <edge id="C2W" from="C" to="W_out" numLanes="2" speed="15.65"/>
    <edge id="C2E" from="C" to="E_out" numLanes="2" speed="15.65"/>
</edges>
